# @package _global_
# mappo on HalfCheetah-2x3: HARL's tuned config tuned_configs/mamujoco/HalfCheetah-v2-2x3/mappo/config.json (d539bad)
algo:
  entropy_coef: 0.01
