# @package _global_
# mappo on MuJoCo-ShadowHandPen: HARL's default harl/configs/algos_cfgs/mappo.yaml (d539bad; HARL has no tuned mappo config here)
algo:
  entropy_coef: 0.01
