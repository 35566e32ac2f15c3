# @package algo
# MADPO on MuJoCo-ShadowHandBlockStack: the paper's Table 4 values.
lam: 0.2
sigma: 500.0
