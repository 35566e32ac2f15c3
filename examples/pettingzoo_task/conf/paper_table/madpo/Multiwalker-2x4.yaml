# @package algo
# MADPO on Multiwalker-2x4: no paper has values for this task; a start, not tuned (env=pettingzoo's).
lam: 0.1
sigma: 30.0
