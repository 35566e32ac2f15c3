# The confirmatory study: does an incentive that acts help? Seeds 1-8 (never the selection's 101-103),
# two partitions of each MA-MuJoCo robot family, 1e6 env steps, the paper's evaluation (budget paper:
# every 25 iterations, 20 deterministic episodes on 10 copies).
#
# Arms, each on the same eight seeds (a seed sets the same initial weights and environment draws for
# every arm, so runs pair by seed):
# - happo: HAPPO as the HARL preset configures it (entropy bonus 0.01 on HalfCheetah and Walker2d, 0 on
#   Ant-2x4 and Ant-4x2);
# - happo_no_entropy: HAPPO without its entropy bonus (MADPO with no incentive is exactly that), the
#   control for MADPO's entropy 0;
# - madpo_table2: MADPO at Table 2's lambda and sigma (sigma 1e3-2e3: numerically HAPPO without entropy);
# - madpo_chosen: the one MADPO arm that sweeps/select.yaml's pre-registered rule picked on seeds
#   101-103 (docs/results/select/README.md), added here after all 72 selection cells had finished and
#   before any cell of this study ran: the term's gradient held at rho = 0.03 times the surrogate's
#   (algo.incentive_target), state kernels of width 3, action kernels of width 1 (selection IQM 0.359,
#   against HAPPO's 0.286 and HAPPO without entropy's 0.266 on the held-out seeds).
#
# 6 scenarios x 8 seeds x 4 arms = 192 cells; if it cannot finish, scenarios are cut, never seeds below
# 8. So it runs scenario by scenario, `scripts/answer_by_scenario.sh` (`madpo sweep sweeps/answer.yaml
# --only env=...` in turn; the plain command runs the same cells seed by seed). Report with
# `scripts/study_docs.sh answer ...` (`madpo report answer --iqm --metric eval`, `--only` for the
# scenarios that are in), as docs/results/answer/README.md gives it.
name: answer
budget: paper
scenarios: [HalfCheetah-2x3, HalfCheetah-6x1, Walker2d-3x2, Walker2d-6x1, Ant-2x4, Ant-4x2]
seeds: 8
overrides:
  budget.total_steps: 1000000
grids:
  - name: happo
    algorithms: [happo]
  - name: happo_no_entropy
    algorithms: [madpo]
    overrides:
      algo.incentive: none
  - name: madpo_table2
    algorithms: [madpo]
  - name: madpo_chosen
    algorithms: [madpo]
    overrides:
      algo.sigma: 1.0
      algo.state_sigma: 3.0
      algo.action_sigma: 1.0
      algo.incentive_target: 0.03
executor:
  workers: 2
