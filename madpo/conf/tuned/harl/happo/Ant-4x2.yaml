# @package _global_
# happo on Ant-4x2: HARL's tuned config tuned_configs/mamujoco/Ant-v2-4x2/happo/config.json (d539bad)
algo:
  entropy_coef: 0.0
