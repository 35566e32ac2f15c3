# @package algo
# MADPO on MuJoCo-ShadowHandPen: the paper's Table 4 values.
lam: 0.2
sigma: 500.0
