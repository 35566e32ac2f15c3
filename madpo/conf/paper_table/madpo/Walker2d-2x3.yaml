# @package algo
# MADPO on Walker2d-2x3: the paper's Table 2 values.
lam: 0.1
sigma: 2000.0
