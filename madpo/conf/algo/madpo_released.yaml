# @package _global_
# MADPO as the authors' released code runs it (hwdou6677/MADPO 0596056, harl/configs/algos_cfgs/madpo.yaml
# and harl/algorithms/actors/madpo.py): one complete preset, the same on every scenario, so the paper's
# Table 2 lambda and sigma never enter. madpo/algos/madpo_released.py lists how it differs from the paper.
algo:
  name: madpo_released
  order: random         # fixed_order: False (the preceding agent is still the one with index i-1)
  entropy_coef: 0.0     # the released code subtracts no entropy bonus while the divergence is on
  lam: 0.05             # div_weight: inter weight; 1 - lam weights the intra term
  sigma: 1.0            # one kernel width for the observation and the log-prob kernels
  div_coef: 1000.0      # the divergence's multiplier (nothing divides by sigma)
  # The released code builds its Gram matrices over the whole 4000-sample batch. A 1000-sample subset
  # costs ~16x less per step; make bench-released-subset prints its bias and spread against the whole batch.
  divergence_samples: 1000
train:
  hidden: [256, 256]
  actor_lr: 0.0005
  critic_lr: 0.0005
  clip: 0.2
  # the HARL preset's settings, stated here so that preset=plain cannot change the released code
  obs_standardize: true
  std: sigmoid
  std_x_coef: 1.0
  std_y_coef: 0.5
  layer_norm: true
  action_map: affine
