# A few hours on 2 cores for the main sweep's 250 cells.
name: short
total_steps: 200000
checkpoint_every: 5
# ~10 evaluations of 5 episodes over the 50 iterations (~25 % more env steps)
eval_interval: 5
eval_episodes: 5
