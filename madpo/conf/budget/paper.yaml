# @package _global_
# The paper's budget: 1e7 environment steps on Multi-Agent MuJoCo (Fig. 2/4/7), 2e7 on Bi-DexHands
# (Table 5); each scenario's env/<name>.yaml says which (paper_steps).
budget:
  name: paper
  total_steps: ${env.paper_steps}
log:
  checkpoint_every: 10
# HARL's evaluation: every 25 iterations, 20 episodes
eval:
  interval: 25
  episodes: 20
