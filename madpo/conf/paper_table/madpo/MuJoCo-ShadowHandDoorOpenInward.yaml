# @package algo
# MADPO on MuJoCo-ShadowHandDoorOpenInward: the paper's Table 4 values.
lam: 0.5
sigma: 500.0
