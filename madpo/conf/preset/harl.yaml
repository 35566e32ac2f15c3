# @package train
# HARL's defaults (PKU-MARL/HARL d539bad) where the paper's tables are silent; docs/baselines.md lists every
# setting that still differs from HARL, the paper or the official A2PO code. preset=plain switches them
# off (raw observations, an unbounded exp std, plain MLPs, actions clipped before the control cost).
obs_standardize: true   # every observation and the critic's state z-scored over its own entries (HARL's MaMuJoCo wrapper)
std: sigmoid            # std = std_y_coef * sigmoid(param / std_x_coef): 0.366 at the start, never above 0.5 (HARL)
std_x_coef: 1.0
std_y_coef: 0.5
init_std: 0.5           # std=exp only
layer_norm: true        # HARL's use_feature_normalization: LayerNorm on the input and after each hidden layer
action_map: affine      # [-1, 1] -> actuator range, physics clamped, control cost on the unclipped control (HARL, gymnasium)
