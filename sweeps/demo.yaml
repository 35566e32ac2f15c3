# The main job's default (`make run`): a sweep small enough for a laptop that still shows learning.
# HalfCheetah-6x1, HAPPO and MADPO (at sigma = 30, where the sigma map found its incentive acting without
# running away; Table 2's sigma = 1000 makes MADPO numerically HAPPO), 2 seeds, 3e5 env steps a cell,
# evaluated every 5 iterations (budget short). 4 cells; about 10 minutes on 2 cores with its report.
name: demo
budget: short
algorithms: [happo, madpo]
scenarios: [HalfCheetah-6x1]
seeds: 2
overrides:
  budget.total_steps: 300000
per_algorithm:
  madpo:
    algo.sigma: 30.0
executor:
  workers: 2
