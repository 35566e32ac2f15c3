# @package algo
# MADPO on Humanoid-17x1: the paper's Table 2 values.
lam: 0.5
sigma: 1000.0
