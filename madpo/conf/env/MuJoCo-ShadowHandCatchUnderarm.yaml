# @package _global_
# MuJoCo-ShadowHandCatchUnderarm: MuJoCo port of Bi-DexHands ShadowHandCatchUnderarm (madpo/envs/dexhands).
# Paper Tables 3-4: [256,256,256], lr 5e-4, clip 0.2; lambda and sigma in paper_table/madpo/.
# Table 3's rollout shape (128 threads x 75 steps) and the 2e7-step paper budget are set here too.
env:
  name: MuJoCo-ShadowHandCatchUnderarm
  obs_mode: local       # local: own hand block + task tail (the original's agent split); global: full obs + one-hot id
  max_episode_steps: 75  # the original's episodeLength
  paper_steps: 20000000 # budget=paper: the paper's Bi-DexHands runs are 2e7 steps (Table 5)
# The scenario's train.* values: paper Tables 3-4 network, learning rates and clip; Table 3 rollout shape.
train:
  n_envs: 128           # paper Table 3: n rollout threads
  rollout_steps: 75     # paper Table 3: episode length (steps per env per iteration)
  hidden: [256, 256, 256]
  actor_lr: 0.0005
  critic_lr: 0.0005
  clip: 0.2
