# CI and quick checks: a few iterations, checkpoint every one.
name: smoke
total_steps: 20000
checkpoint_every: 1
# an evaluation curve of three points, ~30 % more env steps
eval_interval: 2
eval_episodes: 2
