# @package algo
# MADPO on Ant-2x4: the paper's Table 2 values.
lam: 0.5
sigma: 1000.0
