# The pre-registered choice of one MADPO arm for the confirmatory study (sweeps/answer.yaml), made on
# seeds that study never uses (101-103), on one scenario of each robot, at 1e6 env steps with the paper's
# evaluation (budget paper: every 25 iterations, 20 deterministic episodes on 10 copies).
#
# The band searched: where the incentive monitor says the term acts without dominating. Measured on
# HalfCheetah-6x1 over iterations 1-9 (seed 101, algo.effect_every=1), the median effect of the term on
# the update (|step with - step without| / |step without|) was 0.44 at sigma = 1 (gradient ratio 1.5:
# it steers), 0.055 at 2, 0.013 at 3, 3e-4 at 10, 1e-5 at 30 and 3e-8 at Table 2's 1e3
# (docs/checks/incentive_effect_by_sigma.md). So:
# - "sigma": the paper's single width with its weights lambda / sigma, at 1.5, 2 and 3;
# - "target": the term's gradient held at rho = 0.03, 0.1 or 0.3 times the surrogate's
#   (algo.incentive_target), with kernel widths chosen for the kernels, not for the weight: state
#   kernels of width 3 (on the row-standardised states typical squared distances are tens, so
#   exp(-d^2 / 18) spreads over (0, 1) instead of being ~1 everywhere as at sigma >= 30), action
#   kernels of width 1 (the action box's half-width). In the probe (state kernels of width 4 there)
#   rho = 0.1 gave an effect of 0.05, rho = 0.3 0.13.
# Beside them HAPPO as the HARL preset configures it (entropy bonus 0.01 on HalfCheetah-6x1 and
# Walker2d-6x1, 0 on Ant-4x2) and HAPPO without its entropy bonus (MADPO with no incentive: exactly that),
# so the choice can be read against both.
#
# The rule, fixed before any cell ran: the chosen arm is the MADPO arm (of the six in grids "sigma" and
# "target") with the highest IQM over the 9 runs (3 scenarios x 3 seeds) of the final evaluation return,
# each run's score normalised by the scenario's reference scores (harness/reference_scores.json, the
# report's default normalisation); ties go to the arm with the higher mean. It is chosen whatever its
# standing against the HAPPO arms: whether it helps is the confirmatory study's question, not this one's.
# `madpo report select --iqm --metric eval` applies it and docs/results/select/ holds that report.
#
# 8 arms x 3 scenarios x 3 seeds = 72 cells; seed by seed, so a sweep cut short has the same seeds of
# every arm.
name: select
budget: paper
scenarios: [HalfCheetah-6x1, Walker2d-6x1, Ant-4x2]
seeds: [101, 102, 103]
overrides:
  budget.total_steps: 1000000
grids:
  - name: happo
    algorithms: [happo]
  - name: happo_no_entropy
    algorithms: [madpo]
    overrides:
      algo.incentive: none
  - name: sigma
    algorithms: [madpo]
    axes:
      algo.sigma: [1.5, 2.0, 3.0]
  - name: target
    algorithms: [madpo]
    overrides:
      algo.sigma: 1.0  # the weights become lambda and 1 - lambda, which the coefficient then scales
      algo.state_sigma: 3.0
      algo.action_sigma: 1.0
    axes:
      algo.incentive_target: [0.03, 0.1, 0.3]
executor:
  workers: 2
