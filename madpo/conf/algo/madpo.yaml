# MADPO: HAPPO plus the mutual policy divergence of Eq. 3/10, estimated with Eq. 11.
name: madpo
order: random
# The mutual divergence is MADPO's intrinsic reward in place of HAPPO's entropy bonus (Eq. 10; the
# authors' code drops the entropy term when the divergence is on).
entropy_coef: 0.0
incentive: cs          # cs (conditional Cauchy-Schwarz, default) | kl | entropy | none  (paper Fig. 5)
# lam and sigma per scenario (Tables 2 and 4) come from paper_table/madpo/<scenario>.yaml.
lam: ???               # weight of the inter-agent term; 1 - lam weights the intra-agent term
sigma: ???             # Gaussian kernel width; the terms are scaled by lam/sigma and (1-lam)/sigma
# Samples drawn from the 4000-sample batch, once per iteration, for every Gram-matrix estimate. The
# estimator costs ~n^2 per gradient step (at sigma >= 15 with one-dimensional actions a few n^2 products,
# below that three n^2 kernels): 128 keeps MADPO near HAPPO's wall time (make bench-train prints the cost
# at 256 and 1000 too); the paper does not say how many it used.
divergence_samples: 128
# executed: the action kernels compare actions clamped to the action box (what the robot executes), which
# bounds the objective; raw: the sampled actions as they are, whose objective has no maximum (at a small
# sigma agents' means run apart until the loss is nan; madpo/algos/madpo.py).
kernel_actions: executed
# A raw-kernel estimate above this many times the most that executed actions can give ends the run with
# a diagnosis instead of running on into nan.
runaway_factor: 10.0
# Beyond the paper (docs/baselines.md). One sigma sets the state kernels, the action kernels and, through
# lam / sigma, the term's weight at once; these separate them. null: sigma.
state_sigma: null
action_sigma: null
# Multiplies lam / sigma and (1 - lam) / sigma without moving the kernels.
incentive_coef: 1.0
# rho: set the coefficient each iteration, per agent, so the term's gradient norm is rho times the
# surrogate's on the agent's first gradient step (bounded; logged as incentive/coef). null: off.
incentive_target: null
# The preceding agent's samples: fresh (drawn from its updated actor at this iteration's states) or
# stored (its actions in this iteration's batch: Algorithm 1, line 7).
preceding_samples: fresh
# Every this many updates the incentive monitor repeats each agent's update without the term from the
# same start and logs how much the term changed it (incentive/effect); 0: never. It does not change
# training.
effect_every: 25
