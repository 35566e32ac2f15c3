# @package _global_
# ArmReach-2x1: a planar two-joint arm reaching a target, one agent per joint (examples/new_scenario).
# The keys every env group has (madpo/conf/env/*.yaml); the values are this task's, not the paper's.
env:
  name: ArmReach-2x1
  obs_mode: global      # global (state + one-hot agent id) or local (own joint, target, fingertip offset)
  max_episode_steps: 100  # 2 s at 50 Hz
  paper_steps: 1000000  # budget=paper: no paper has this task; a million steps learns it
# The scenario's train.* values.
train:
  n_envs: 20
  rollout_steps: 100    # one episode per env per iteration; batch = 20 x 100 = 2000
  hidden: [64, 64]
  actor_lr: 0.0005
  critic_lr: 0.0005
  clip: 0.2
