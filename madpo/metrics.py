"""Metric field names, defined once: the trainer writes them, the run log and the report read them.

Topics are in madpo/sink.py (TOPIC_ITERATION, TOPIC_EPISODE, TOPIC_EVAL); every record has an int
ITERATION field.
"""

from __future__ import annotations

# Fields of both topics.
ITERATION = "iteration"
ENV_STEPS = "env_steps"  # environment steps (per env copy, summed over copies) taken so far

# Iteration topic: progress and timing.
WALL_TIME = "wall_time"  # seconds since this attempt started (a resumed run restarts its clock)
CPU_TIME = "cpu_time"  # process CPU seconds in this attempt
STEPS_PER_S = "steps_per_s"  # env steps per wall second over this iteration (rollout + update)
ROLLOUT_TIME = "time/rollout"  # wall seconds of this iteration's rollout
UPDATE_TIME = "time/update"  # wall seconds of this iteration's GAE + update
EPISODE_RETURN = "episode_return"  # mean return of the episodes finished during the iteration, or None
EPISODE_LENGTH = "episode_length"  # mean length of those episodes, or None

# Iteration topic: losses and diagnostics (means over agents and gradient steps).
LOSS_POLICY = "loss/policy"  # clipped surrogate loss (the extrinsic part only)
LOSS_VALUE = "loss/value"  # Huber loss on normalised returns
ENTROPY = "entropy"  # Gaussian policy entropy, nats, mean over agents
KL_OLD = "kl_old"  # KL(rollout policy || updated policy), k3 estimator on the batch, mean over agents
CLIP_FRACTION = "clip_fraction"  # share of samples whose ratio left [1 - clip, 1 + clip]
GRAD_NORM_ACTOR = "grad_norm/actor"  # pre-clipping gradient norm, mean over actor steps
GRAD_NORM_CRITIC = "grad_norm/critic"
LR_ACTOR = "lr/actor"
LR_CRITIC = "lr/critic"
VALUE_MEAN = "value/mean"  # mean denormalised V(s) over the batch
ADVANTAGE_STD = "advantage/std"  # std of the raw GAE advantages, before normalisation
FACTOR_MEAN = "factor/mean"  # HAPPO's M factor (Eq. 2) before the last agent's update, mean over the batch
DIV_INTER = "div/inter"  # MADPO: estimate of D(pi_k^i || pibar_k^{i-1}), mean over agents that have one
DIV_INTRA = "div/intra"  # MADPO: estimate of D(pi_k^i || pibar_{k-1}^i), mean over agents that have one
INCENTIVE = "incentive"  # MADPO: the weighted intrinsic term added to the objective, mean over agents
# The incentive's weight, measured by the incentive monitor (madpo/algos/monitor.py) for every agent
# (mean over agents, and per agent with per_agent()):
# - on every gradient step, the norm of the term's gradient over the surrogate's (with its entropy bonus),
#   both with respect to the actor's parameters before clipping: the mean over the update's steps and
#   the largest step;
# - on the iterations where the effect is measured (algo.effect_every), the update repeated without the
#   term from the same start: the norm of the difference of the two parameter steps over the norm of the
#   step without the term (0: the term changes nothing; 1: as much as the reward's whole step), and the
#   KL between the two updated policies on the agent's batch over the update's own KL to the rollout
#   policy. The report's verdicts (negligible / acts / dominant) read INCENTIVE_EFFECT.
# MADPO with executed-action kernels: the share of the current policy's samples outside the action box,
# where the clamped samples give the incentive no gradient (near 1: the incentive is saturated, stuck
# at its bound rather than negligible).
OUTSIDE_BOX = "incentive/outside_box"
INCENTIVE_GRAD_RATIO = "incentive/grad_ratio"  # mean over the update's gradient steps
INCENTIVE_GRAD_RATIO_MAX = "incentive/grad_ratio_max"  # largest over the update's gradient steps
INCENTIVE_EFFECT = "incentive/effect"  # |step with - step without| / |step without| (effect iterations)
INCENTIVE_EFFECT_KL = "incentive/effect_kl"  # KL(without || with) / KL(rollout || with) (effect iterations)
INCENTIVE_COEF = "incentive/coef"  # the multiplier of lam / sigma and (1 - lam) / sigma this iteration


def per_agent(name: str, agent: int) -> str:
    """The per-agent field of a diagnostic that is also logged as a mean over agents: 'div/inter/agent3'."""
    return f"{name}/agent{agent}"


# Eval topic (plus ITERATION and ENV_STEPS): one record per deterministic evaluation (madpo/evaluate.py).
EVAL_RETURN = "eval/return"  # mean return of the evaluation's episodes (mean actions, own env copies)
EVAL_RETURN_STD = "eval/return_std"
EVAL_RETURN_MIN = "eval/return_min"
EVAL_RETURN_MAX = "eval/return_max"
EVAL_LENGTH = "eval/length"  # mean episode length
EVAL_EPISODES = "eval/episodes"  # how many episodes the statistics are over
EVAL_TIME = "time/eval"  # wall seconds of the evaluation

# Episode topic (plus ITERATION and ENV_STEPS).
RETURN = "return"
LENGTH = "length"

# Fields that depend on the machine, not on the computation: excluded when comparing runs bit for bit.
TIMING_FIELDS: tuple[str, ...] = (WALL_TIME, CPU_TIME, STEPS_PER_S, ROLLOUT_TIME, UPDATE_TIME, EVAL_TIME)
