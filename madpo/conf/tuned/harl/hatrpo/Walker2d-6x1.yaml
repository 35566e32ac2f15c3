# @package _global_
# hatrpo on Walker2d-6x1: HARL's tuned config tuned_configs/mamujoco/Walker2d-v2-6x1/hatrpo/config.json (d539bad)
algo:
  kl_threshold: 0.005
