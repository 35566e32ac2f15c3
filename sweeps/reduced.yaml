# The reduced reproduction: the paper's comparison (Fig. 4) cut to what fits in about two hours of
# 2 cores, evaluated as HARL evaluates (budget paper: every 25 iterations, 20 deterministic episodes on 10
# copies). Arms: the four baselines, MADPO at Table 2's sigma, MADPO at sigma = 30 (the best arm of the sigma
# map, docs/results/sigma_map), and the authors' released code as a preset.
#
# What was cut, and why: the full grid (3 robots x 7 arms x 5 seeds x 1e6 steps) is about 24 hours here,
# because the released preset costs about 8x HAPPO (212 against 1800 env steps/s on HalfCheetah-6x1) and
# HATRPO about 2x. So: 5e5 steps instead of 1e6, 2 seeds instead of 5, and the released preset on
# HalfCheetah-6x1 only: 38 cells, about 2.7 hours on 2 cores. Cells run seed by seed, so a sweep cut short
# still has the same seeds of every arm; raising `seeds:` later adds seeds and keeps the cells already run.
name: reduced
budget: paper
scenarios: [HalfCheetah-6x1, Walker2d-6x1, Ant-4x2]
seeds: 2
overrides:
  budget.total_steps: 500000
grids:
  - name: baselines
    algorithms: [happo, mappo, hatrpo, a2po]
  - name: madpo_table2
    algorithms: [madpo]
  - name: madpo_sigma30
    algorithms: [madpo]
    overrides:
      algo.sigma: 30.0
  - name: released
    algorithms: [madpo_released]
    scenarios: [HalfCheetah-6x1]
executor:
  workers: 2
