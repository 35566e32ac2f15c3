# @package algo
# MADPO on MuJoCo-ShadowHandDoorOpenOutward: the paper's Table 4 values.
lam: 0.5
sigma: 1000.0
