# @package _global_
# hatrpo on Ant-4x2: HARL's tuned config tuned_configs/mamujoco/Ant-v2-4x2/hatrpo/config.json (d539bad)
algo:
  kl_threshold: 0.005
