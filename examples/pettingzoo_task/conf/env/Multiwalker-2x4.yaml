# @package _global_
# Multiwalker-2x4: PettingZoo's SISL multiwalker with 2 walkers of 4 joints each (examples/pettingzoo_task),
# built like env=pettingzoo from the factory and keyword arguments named here. Needs pettingzoo[sisl].
env:
  name: Multiwalker-2x4
  factory: pettingzoo.sisl.multiwalker_v10:parallel_env
  kwargs: {n_walkers: 2}  # the rest as PettingZoo's defaults (max_cycles 500, shared reward)
  obs_mode: local       # each walker's own 31 observations
  max_episode_steps: 500  # the env's max_cycles
  paper_steps: 1000000  # budget=paper: no paper in this repository runs it
train:
  n_envs: 10
  rollout_steps: 200
  hidden: [64, 64]
  actor_lr: 0.0005
  critic_lr: 0.0005
  clip: 0.2
