"""A2PO: "Order Matters: Agent-by-agent Policy Optimization" (Wang et al., ICLR 2023, arXiv 2302.06205).

Agents are updated one after another (each runs all its PPO epochs before the next starts, the released
code's MuJoCo setting `--loop_order agent`), and agent e_k, the k-th of n in this iteration's order, uses
samples that its already-updated predecessors e_1..e_{k-1} no longer generate. What is followed:

1. Preceding-agent off-policy correction (PreOPC; a third-party reimplementation cites it as Eq. 2): agent
   e_k's advantage is a GAE-style sum whose trace is cut by the truncated joint ratio of its predecessors,

       A_t = delta_t + sum_{l>=1} (gamma lam)^l (prod_{j=1..l} c_{t+j}) delta_{t+l},
       c_t = min(c_bar, prod_{m<k} pibar^{e_m}(a_t^{e_m} | o_t) / pi_old^{e_m}(a_t^{e_m} | o_t)),

   with delta_t the TD error of the shared critic (truncation bootstrapped, termination not) and the sum
   stopped at episode ends; c_bar = `trace_clip` (released default 1, Retrace's cut). The first agent has
   plain GAE. Each corrected advantage is normalised over the batch, as the released code does.
2. The clipped objective with the predecessors' ratio (cited as Eq. 6): with r the agent's own ratio and
   g = clip(prod_{m<k} pibar^{e_m} / pi_old^{e_m}, 1 - eps_pre, 1 + eps_pre),

       L = E[min(r g A, clip(r g, 1 - eps_k, 1 + eps_k) A)],

   the clip acting on the product (released: clip_others on the product, clip_before_prod off).
   eps_pre = `preceding_clip_ratio` x train.clip (released MuJoCo configs: others_clip_param 0.1 for clip
   0.2, 0.05 for 0.1).
3. Adaptive clipping: eps_k = eps ((1 - w) + w k / n), w = `adaptive_clip_weight` (released
   `near_linear`, weight 0.5), so early agents, whose data are on-policy, move less far.
4. Agent order `semi_greedy` (released default): agents are scored by mean_t |A_t / V_t| (normalised
   advantage over the rollout value, as the released `_get_agent_sequence`) and taken alternately the
   highest-scoring remaining agent and a uniformly random remaining one. `random`, `default` and
   `specialization` are HAPPO's orders.

Simplified, and why:
- One V critic on the global state shared by all agents (this project's CTDE base), trained once after
  all actors on the uncorrected GAE returns. The released code trains one critic per agent, each on its
  own PreOPC-corrected returns, in an extra critic-only pass (`--use_two_stage`). With one critic every
  agent's score in item 4 is the same, so the greedy picks are ties, broken uniformly at random: in this
  project semi_greedy draws a uniformly random order. (In the released MuJoCo runs the scores differ only
  through the separate critics, which all estimate values of the same shared reward, each from its own
  corrected returns.)
- Networks and shared hyperparameters are the project's (paper Tables 1-2: MLP actors, 5 PPO epochs,
  gae_lambda 0.95), not the released A2PO MuJoCo configs (recurrent actors, tanh means, gae_lambda 0.93).
- Ratios are joint densities (products over action dimensions); the released MuJoCo configs average the
  per-dimension ratios (`action_aggregation: mean`).
- The trace uses lam once per step, as Retrace; the released `gae_trace` multiplies the truncated ratio
  by gae_lambda on top of the (gamma gae_lambda)^l factor, i.e. lam twice.
- Equation numbers: only the abstract and introduction of the paper could be read from here; the numbers
  above are the ones a third-party reimplementation cites, and the formulas follow the released code.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from madpo.algos.base import register
from madpo.algos.sequential import AgentObjective, Preceding, Sequential
from madpo.data import Batch


def adaptive_clip(clip: float, position: int, n_agents: int, weight: float) -> float:
    """eps_k = eps ((1 - w) + w k / n) for the agent updated at 1-based `position` k of n."""
    return clip * ((1.0 - weight) + weight * position / n_agents)


def preopc_advantages(
    advantages: Tensor, dones: Tensor, trace: Tensor, gamma: float, gae_lambda: float
) -> Tensor:
    """Re-weight GAE advantages [T, n_envs] by the per-step trace c_t [T, n_envs] (PreOPC).

    The TD errors are recovered from the GAE recursion A_t = delta_t + gamma lam (1 - done_t) A_{t+1};
    the corrected advantage is A'_t = delta_t + gamma lam (1 - done_t) c_{t+1} A'_{t+1}. With c = 1 it is
    GAE again.
    """
    carry = (~dones).to(advantages.dtype) * (gamma * gae_lambda)
    following = torch.cat([advantages[1:], torch.zeros_like(advantages[:1])])
    deltas = advantages - carry * following
    carry = carry * torch.cat([trace[1:], torch.ones_like(trace[:1])])
    corrected = torch.empty_like(advantages)
    acc = torch.zeros_like(advantages[0])
    for t in range(advantages.shape[0] - 1, -1, -1):
        acc = deltas[t] + carry[t] * acc
        corrected[t] = acc
    return corrected


def order_scores(advantages: Tensor, values: Tensor, floor: float = 1e-8) -> Tensor:
    """Each agent's mean |A / V|: advantages [n_agents, B] (or [B], shared), values [B] -> [n_agents]."""
    ratio = advantages.abs() / values.abs().clamp_min(floor)
    return ratio.mean(-1)


def semi_greedy_order(scores: np.ndarray, rng: np.random.Generator) -> list[int]:
    """Alternate the highest-scoring remaining agent and a uniformly random remaining one.

    Equal scores are ordered at random (a random permutation before a stable sort), so ties favour no agent.
    """
    shuffled = rng.permutation(len(scores))
    remaining = [int(i) for i in shuffled[np.argsort(-np.asarray(scores)[shuffled], kind="stable")]]
    order: list[int] = []
    while remaining:
        order.append(remaining.pop(0))
        if remaining:
            order.append(remaining.pop(int(rng.integers(len(remaining)))))
    return order


@register
class A2PO(Sequential):
    name = "a2po"

    def update_order(self, batch: Batch) -> list[int]:
        if self.cfg.algo.order != "semi_greedy":
            return self.agent_order()
        advantages = self.normalized_advantages(batch)  # one critic: the same for every agent
        scores = order_scores(advantages.expand(self.spec.n_agents, -1), batch.value_preds)
        return semi_greedy_order(scores.numpy(), self.rng)

    def agent_objective(
        self, batch: Batch, advantages: Tensor, position: int, agent: int, preceding: Preceding
    ) -> AgentObjective:
        algo, train = self.cfg.algo, self.train_cfg
        if batch.dones is None:
            raise ValueError("A2PO needs batch.dones to correct advantages along trajectories")
        if position > 0:  # item 1: the predecessors' truncated joint ratio cuts the GAE trace (PreOPC)
            steps, n_envs = batch.dones.shape
            trace = torch.exp(preceding.log_ratio.clamp(max=math.log(algo.trace_clip))).reshape(steps, n_envs)
            corrected = preopc_advantages(
                batch.advantages.reshape(steps, n_envs), batch.dones, trace, train.gamma, train.gae_lambda
            ).reshape(-1)
            advantages = self.normalized_advantages(batch._replace(advantages=corrected))
        pre_clip = algo.preceding_clip_ratio * train.clip  # item 2: their clipped ratio scales the agent's
        scale = torch.exp(preceding.log_ratio.clamp(math.log(1.0 - pre_clip), math.log(1.0 + pre_clip)))
        # item 3: early agents, whose data are on-policy, move less far
        clip = adaptive_clip(train.clip, position + 1, self.spec.n_agents, algo.adaptive_clip_weight)
        return AgentObjective(advantages, scale, ratio_scale=scale, clip=clip)
