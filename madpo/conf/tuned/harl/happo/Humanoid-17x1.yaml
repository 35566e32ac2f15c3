# @package _global_
# happo on Humanoid-17x1: HARL's tuned config tuned_configs/mamujoco/Humanoid-v2-17x1/happo/config.json (d539bad)
algo:
  entropy_coef: 0.0
