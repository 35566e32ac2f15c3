# The authors' released code as one preset (algo=madpo_released) beside HAPPO: does it learn, and does it
# stay finite? Three seeds of 1e6 env steps on HalfCheetah-6x1 (docs/results/released). The preset's
# Gram matrices use 1000 of the 4000 samples (make bench-released-subset prints that subset's bias
# against the whole batch); each of its updates costs several HAPPO updates, so allow ~1 h per cell on
# one core.
name: released
budget: short
algorithms: [madpo_released, happo]
scenarios: [HalfCheetah-6x1]
seeds: 3
overrides:
  budget.total_steps: 1000000
executor:
  workers: 2
