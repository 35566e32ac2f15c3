# The reduced reproduction (issue 14): the paper's comparison on three robots at 1e6 env steps, evaluated
# as HARL evaluates (budget paper: every 25 iterations, 20 deterministic episodes on 10 copies). Arms: the
# four baselines, MADPO at Table 2's sigma, MADPO at sigma = 30 (the best arm of the sigma map,
# docs/results/sigma_map), and the authors' released code as a preset. 3 x 7 x 5 = 105 cells: about 9
# hours on 2 cores (HATRPO and the released preset cost 3-5x HAPPO), so it runs over several sittings
# (done cells are kept; interrupted ones resume from their checkpoints).
name: reduced
budget: paper
scenarios: [HalfCheetah-6x1, Walker2d-6x1, Ant-4x2]
seeds: 5
overrides:
  budget.total_steps: 1000000
grids:
  # HAPPO first: its cells are also madpo's side of the HARL validation (docs/validation)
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
executor:
  workers: 2
