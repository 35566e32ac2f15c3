# Where does MADPO's incentive act without running away, and does any sigma beat HAPPO? The paper
# variant (Eq. 10/11, executed-action kernels, HARL preset) over kernel widths sigma = 0.3 ... 1000 (Table 2
# uses 1e3), on one HalfCheetah, one Walker2d and one Ant scenario, with HAPPO beside it. lambda stays at
# each scenario's Table 2 value. 27 cells per seed at 3e5 env steps each: about 40 minutes per seed on 2
# cores (a first map; raise seeds and budget.total_steps for a tighter answer: done cells are kept).
name: sigma_map
budget: short
scenarios: [HalfCheetah-6x1, Walker2d-6x1, Ant-4x2]
seeds: 2
overrides:
  budget.total_steps: 300000
grids:
  - name: reference
    algorithms: [happo]
  - name: sigma
    algorithms: [madpo]
    axes:
      algo.sigma: [0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0]
executor:
  workers: 2
