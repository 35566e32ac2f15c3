# @package _global_
# mappo on Walker2d-6x1: HARL's tuned config tuned_configs/mamujoco/Walker2d-v2-6x1/mappo/config.json (d539bad)
algo:
  entropy_coef: 0.01
