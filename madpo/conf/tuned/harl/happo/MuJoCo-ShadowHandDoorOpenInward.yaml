# @package _global_
# happo on MuJoCo-ShadowHandDoorOpenInward: HARL's default harl/configs/algos_cfgs/happo.yaml (d539bad; HARL has no tuned happo config here)
algo:
  entropy_coef: 0.01
