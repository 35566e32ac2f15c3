# @package _global_
# A few hours on 2 cores for the main sweep's 250 cells.
budget:
  name: short
  total_steps: 200000
log:
  checkpoint_every: 5
# ~10 evaluations of 5 episodes over the 50 iterations (~25 % more env steps)
eval:
  interval: 5
  episodes: 5
