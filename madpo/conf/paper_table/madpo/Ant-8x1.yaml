# @package algo
# MADPO on Ant-8x1: the paper's Table 2 values.
lam: 0.5
sigma: 1000.0
