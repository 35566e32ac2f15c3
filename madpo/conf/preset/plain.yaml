# @package train
# The trainer without HARL's defaults: raw observations, exp(log_std) from 0.5 without a bound, plain MLPs,
# actions clipped to the actuator ranges before the control cost is charged.
obs_standardize: false
std: exp
std_x_coef: 1.0         # std=sigmoid only
std_y_coef: 0.5         # std=sigmoid only
init_std: 0.5
layer_norm: false
action_map: clip
