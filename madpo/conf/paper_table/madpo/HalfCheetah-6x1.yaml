# @package algo
# MADPO on HalfCheetah-6x1: the paper's Table 2 values.
lam: 0.1
sigma: 1000.0
