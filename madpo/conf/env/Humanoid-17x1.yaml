# @package _global_
# Humanoid-17x1: paper Table 2 (Multi-Agent MuJoCo).
env:
  name: Humanoid-17x1
  obs_mode: global      # global (full state + one-hot agent id, as HARL/MADPO code) or local (MaMuJoCo obs)
  agent_obsk: 1         # neighbourhood depth for obs_mode=local
  max_episode_steps: 1000
  paper_steps: 10000000 # budget=paper: the paper's 1e7 steps (Table 5)
# The scenario's train.* values: paper Table 2 network, learning rates and clip; Table 1 rollout shape.
train:
  n_envs: 20            # paper Table 1: n rollout threads
  rollout_steps: 200    # paper Table 1: episode length; batch = 20 x 200 = 4000
  hidden: [256, 256]
  actor_lr: 0.0005
  critic_lr: 0.0005
  clip: 0.1
