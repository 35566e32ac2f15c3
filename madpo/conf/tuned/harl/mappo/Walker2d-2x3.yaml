# @package _global_
# mappo on Walker2d-2x3: HARL's tuned config tuned_configs/mamujoco/Walker2d-v2-2x3/mappo/config.json (d539bad)
algo:
  entropy_coef: 0.0
