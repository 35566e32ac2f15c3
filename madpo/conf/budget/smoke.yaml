# @package _global_
# CI and quick checks: a few iterations, checkpoint every one.
budget:
  name: smoke
  total_steps: 20000
log:
  checkpoint_every: 1
# an evaluation curve of three points, ~30 % more env steps
eval:
  interval: 2
  episodes: 2
