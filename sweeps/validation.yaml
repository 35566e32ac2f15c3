# madpo's side of the HARL validation (issue 14, docs/validation): HAPPO on the two robots HARL's reference
# runs cover (scripts/harl_reference.sh), 1e6 env steps, evaluated as HARL evaluates (budget paper: every 25
# iterations, 20 deterministic episodes on 10 copies). 2 x 5 = 10 cells, about 2.5 h on 2 cores.
name: validation
budget: paper
scenarios: [HalfCheetah-6x1, Walker2d-6x1]
seeds: 5
algorithms: [happo]
overrides:
  budget.total_steps: 1000000
executor:
  workers: 1
