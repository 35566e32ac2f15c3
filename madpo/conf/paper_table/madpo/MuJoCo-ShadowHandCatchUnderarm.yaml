# @package algo
# MADPO on MuJoCo-ShadowHandCatchUnderarm: the paper's Table 4 values.
lam: 0.2
sigma: 1000.0
