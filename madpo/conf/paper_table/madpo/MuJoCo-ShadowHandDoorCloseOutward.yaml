# @package algo
# MADPO on MuJoCo-ShadowHandDoorCloseOutward: the paper's Table 4 values.
lam: 0.5
sigma: 1000.0
