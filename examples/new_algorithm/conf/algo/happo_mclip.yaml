# HAPPO with its factor M clipped to [1 - factor_clip, 1 + factor_clip] (examples/new_algorithm).
name: happo_mclip
order: random          # random (fresh permutation each iteration) | default | specialization
entropy_coef: 0.0
factor_clip: 0.2       # in (0, 1); PPO's clip range, applied to the preceding agents' joint ratio
