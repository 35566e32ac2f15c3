"""What the trainer and an algorithm exchange: the environment's spec and one iteration's batch.

A module of its own so that storage (madpo/buffer.py) and the trainer use these types without loading
the algorithm registry.
"""

from __future__ import annotations

from typing import NamedTuple

from torch import Tensor


class Batch(NamedTuple):
    """One iteration's samples, flattened over (step, env): B = rollout_steps * n_envs."""

    obs: Tensor  # [n_agents, B, obs_dim] per-agent observations (zero-padded to the largest agent's)
    state: Tensor  # [B, state_dim] global state (critic input, and the state kernels of MADPO)
    actions: Tensor  # [n_agents, B, act_dim] sampled (unclipped) actions
    old_log_probs: Tensor  # [n_agents, B] log pi_old(a^i | o^i), summed over action dimensions
    old_means: Tensor  # [n_agents, B, act_dim] rollout policy means
    old_log_std: Tensor  # [n_agents, act_dim] rollout policy log-stds
    advantages: Tensor  # [B] GAE advantages (raw, not normalised)
    returns: Tensor  # [B] value targets (advantages + values), in reward units
    value_preds: Tensor  # [B] critic outputs at rollout time, normalised units (for the clipped value loss)
    # [rollout_steps, n_envs] episode ended at this step (terminated or truncated): for estimators that
    # re-weight the GAE sum along trajectories (A2PO's off-policy correction); B = rollout_steps * n_envs
    dones: Tensor | None = None


class EnvSpec(NamedTuple):
    """What an algorithm needs to know about the environment."""

    n_agents: int
    obs_dim: int  # the largest agent observation size (smaller ones are zero-padded)
    act_dim: int  # every agent's action size (equal within each supported scenario)
    state_dim: int
    default_order: list[int]
    specialization_order: list[int]
    # Each agent's action box in the policy's units ([n_agents][act_dim]): what the environment can execute
    # (train.action_map=affine: [-1, 1]; clip: the actuator ranges). None: [-1, 1] for every dimension.
    act_low: list[list[float]] | None = None
    act_high: list[list[float]] | None = None
