"""Rollout storage (preallocated once, written in place every step) and GAE with truncation bootstrapping."""

from __future__ import annotations

import torch
from torch import Tensor

from madpo.data import Batch


def compute_gae(
    rewards: Tensor, values: Tensor, next_values: Tensor, dones: Tensor, gamma: float, gae_lambda: float
) -> tuple[Tensor, Tensor]:
    """Generalised advantage estimation over [T, n_envs] tensors, returning (advantages, returns).

    `next_values[t]` is the bootstrap value after step t: V(s_{t+1}) while the episode goes on,
    V(final state) when it was truncated by the time limit, 0 when it terminated. `dones[t]` (terminated
    or truncated) stops the advantage from flowing back across an episode boundary.
    """
    advantages = torch.zeros_like(rewards)
    gae = torch.zeros_like(rewards[0])
    carry = (~dones).to(rewards.dtype) * (gamma * gae_lambda)
    deltas = rewards + gamma * next_values - values
    for t in range(rewards.shape[0] - 1, -1, -1):
        gae = deltas[t] + carry[t] * gae
        advantages[t] = gae
    return advantages, advantages + values


class RolloutBuffer:
    """One iteration's samples, laid out [agent, step, env, ...] so the flattened batch is a view."""

    def __init__(self, n_agents: int, steps: int, n_envs: int, obs_dim: int, act_dim: int, state_dim: int):
        self.steps, self.n_envs = steps, n_envs
        self.obs = torch.zeros(n_agents, steps, n_envs, obs_dim)
        self.actions = torch.zeros(n_agents, steps, n_envs, act_dim)
        self.means = torch.zeros(n_agents, steps, n_envs, act_dim)
        self.log_probs = torch.zeros(n_agents, steps, n_envs)
        self.state = torch.zeros(steps, n_envs, state_dim)
        self.values = torch.zeros(steps, n_envs)  # critic outputs (normalised units) at rollout time
        self.rewards = torch.zeros(steps, n_envs)
        self.terminated = torch.zeros(steps, n_envs, dtype=torch.bool)
        self.truncated = torch.zeros(steps, n_envs, dtype=torch.bool)
        self.truncation_values = torch.zeros(steps, n_envs)  # V(final state), normalised, where truncated
        self.last_values = torch.zeros(n_envs)  # V(state after the last step), normalised
        self.log_std = torch.zeros(n_agents, act_dim)
        # numpy views of the same memory, for writing env outputs without a copy through torch
        self.obs_np = self.obs.numpy()
        self.state_np = self.state.numpy()
        self.rewards_np = self.rewards.numpy()
        self.terminated_np = self.terminated.numpy()
        self.truncated_np = self.truncated.numpy()

    def batch(self, denormalize, gamma: float, gae_lambda: float) -> Batch:
        """Compute GAE (values denormalised with `denormalize`) and flatten to a Batch."""
        values = denormalize(self.values)
        next_values = torch.cat([values[1:], denormalize(self.last_values)[None]])
        next_values = torch.where(self.truncated, denormalize(self.truncation_values), next_values)
        next_values = torch.where(self.terminated, torch.zeros_like(next_values), next_values)
        dones = self.terminated | self.truncated
        advantages, returns = compute_gae(self.rewards, values, next_values, dones, gamma, gae_lambda)
        n_agents = self.obs.shape[0]
        n = self.steps * self.n_envs
        return Batch(
            obs=self.obs.reshape(n_agents, n, -1).clone(),
            state=self.state.reshape(n, -1).clone(),
            actions=self.actions.reshape(n_agents, n, -1).clone(),
            old_log_probs=self.log_probs.reshape(n_agents, n).clone(),
            old_means=self.means.reshape(n_agents, n, -1).clone(),
            old_log_std=self.log_std.clone(),
            advantages=advantages.reshape(n),
            returns=returns.reshape(n),
            value_preds=self.values.reshape(n).clone(),
            dones=dones,
        )
