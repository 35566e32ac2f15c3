# @package algo
# MADPO on env=pettingzoo: no paper has values for an env named at run time; these are a start, not tuned
# (sigma 30 as the README's demo). Set algo.lam and algo.sigma for your env.
lam: 0.1
sigma: 30.0
