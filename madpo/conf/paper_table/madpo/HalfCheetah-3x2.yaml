# @package algo
# MADPO on HalfCheetah-3x2: the paper's Table 2 values.
lam: 0.2
sigma: 1000.0
