# The main job's default (`make run`): a sweep small enough for a laptop that still shows learning.
# HalfCheetah-6x1, HAPPO and MADPO at sigma = 2, where its incentive changes each update by about 5 %
# (docs/checks/incentive_effect_by_sigma.md; at Table 2's sigma = 1000, and at 30, MADPO is numerically
# HAPPO without its entropy bonus), 2 seeds, 3e5 env steps a cell, evaluated every 5 iterations (budget
# short). 4 cells; a few minutes on 2 cores with its report.
name: demo
budget: short
algorithms: [happo, madpo]
scenarios: [HalfCheetah-6x1]
seeds: 2
overrides:
  budget.total_steps: 300000
per_algorithm:
  madpo:
    algo.sigma: 2.0
executor:
  workers: 2
