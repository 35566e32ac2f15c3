# madpo's side of the HARL validation (docs/validation): HAPPO on the two robots HARL's reference
# runs cover (scripts/harl_reference.sh), 1e6 env steps, evaluated as HARL evaluates (budget paper: every 25
# iterations, 20 deterministic episodes on 10 copies). 2 x 5 = 10 cells, about 2.5 h on 2 cores.
#
# Grid "table2" is madpo's HAPPO as the paper configures it (Table 2's networks, learning rates and clip).
# Grid "harl_settings" gives it the settings HARL's own runs use where Table 2 differs, so a gap between the
# two code bases can be told apart from a gap between two hyperparameter sets: HalfCheetah-6x1 HARL's
# defaults ([128, 128]; Table 2: [64, 64]), Walker2d-6x1 HARL's tuned config ([128, 128, 128], learning
# rates 5e-4, clip 0.1; Table 2: [256, 256], 1e-3, 0.05). Entropy coefficients are HARL's in both grids.
name: validation
budget: paper
scenarios: [HalfCheetah-6x1, Walker2d-6x1]
seeds: 5
algorithms: [happo]
overrides:
  budget.total_steps: 1000000
grids:
  - name: table2
  - name: harl_settings
    per_scenario:
      HalfCheetah-6x1: {train.hidden: [128, 128]}
      Walker2d-6x1: {train.hidden: [128, 128, 128], train.actor_lr: 0.0005, train.critic_lr: 0.0005, train.clip: 0.1}
executor:
  workers: 1
