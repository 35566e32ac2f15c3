# @package _global_
# Any PettingZoo ParallelEnv with Box (continuous) action spaces, built by the factory named here with the
# keyword arguments under env.kwargs (madpo/envs/pettingzoo.py), e.g.
#   madpo train env=pettingzoo env.factory=pettingzoo.sisl.multiwalker_v10:parallel_env 'env.kwargs={n_walkers: 2}'
env:
  name: pettingzoo
  factory: null         # package.module:function returning a ParallelEnv; required
  kwargs: null          # keyword arguments of the factory, e.g. 'env.kwargs={n_walkers: 2}'
  obs_mode: local       # local: each agent's own observation from the env; global: the state + a one-hot agent id
  max_episode_steps: 1000  # a time limit on top of the env's own (a truncation either way)
  paper_steps: 10000000 # budget=paper's steps
train:
  n_envs: 10
  rollout_steps: 200
  hidden: [64, 64]
  actor_lr: 0.0005
  critic_lr: 0.0005
  clip: 0.2
