# @package algo
# MADPO on MuJoCo-ShadowHandOver: the paper's Table 4 values.
lam: 0.2
sigma: 500.0
