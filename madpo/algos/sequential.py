"""The sequential scheme that HAPPO, HATRPO, A2PO and MADPO share, stated once.

Each iteration the agents are updated one after another in an order (`update_order`). Before agent i_m's
update, the agents already updated this iteration have changed the joint policy that generated the batch:
their joint ratio pibar / pi_old on the batch (`Preceding`) is what each algorithm folds into the next
agent's objective (HAPPO: the factor M of Eq. 2; A2PO: a truncated trace and a clipped ratio). After all
actors the critic is trained once. A subclass says only what differs:

- `agent_objective`: the per-sample weights (and ratio scale, clip) of one agent's surrogate;
- `incentive_for`: an intrinsic term in that agent's objective (MADPO's divergence), None for none; the
  incentive monitor (madpo/algos/monitor.py) measures it;
- `begin_iteration` / `end_iteration`: what the iteration's incentives share, and what is kept of it;
- `update_actor` (madpo/algos/base.py): the per-agent step itself (PPO epochs; HATRPO's trust region).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
from torch import Tensor

from madpo import metrics as M
from madpo.algos.base import ActorStep, Algorithm, Incentive, NonFiniteLoss, Stats
from madpo.algos.monitor import IncentiveMonitor, MonitoredIncentive
from madpo.data import Batch


class Preceding(NamedTuple):
    """What the agents updated earlier in this iteration leave to the next one."""

    factor: Tensor  # [B] their joint ratio pibar / pi_old, as a running product (HAPPO's M, Eq. 2)
    log_ratio: Tensor  # [B] the same as a running sum of log-ratios (for clamping: A2PO)
    agent: int | None  # the agent updated just before (None before the first)


class AgentObjective(NamedTuple):
    """One agent's surrogate: maximise E[min(r s w, clip(r s) w)] with r its own ratio."""

    weights: Tensor  # [B] w: the advantage, weighted as the algorithm folds in the preceding agents
    factor: Tensor  # [B] the preceding agents' weight in w or s, logged for the last agent (M.FACTOR_MEAN)
    ratio_scale: Tensor | None = None  # [B] s, fixed per sample (None: 1)
    clip: float | None = None  # the clip range (None: train.clip)


class Sequential(Algorithm):
    """Agents update one after another; each sees the ones updated before it through `Preceding`."""

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.monitor = IncentiveMonitor(self.cfg.algo)  # measures the incentive of algorithms that have one

    def update(self, batch: Batch) -> dict[str, float]:
        advantages = self.normalized_advantages(batch)
        order = self.update_order(batch)
        context = self.begin_iteration(batch)
        self.monitor.begin_iteration(self.updates)
        ones = torch.ones_like(advantages)
        preceding = Preceding(ones, torch.zeros_like(advantages), None)
        stats = Stats()
        try:
            for position, agent in enumerate(order):
                objective = self.agent_objective(batch, advantages, position, agent, preceding)
                incentive = self.incentive_for(context, batch, agent, preceding.agent)
                step = self.actor_step(batch, agent, objective, incentive)
                stats.add(step.stats)
                if position == len(order) - 1:
                    stats.add({M.FACTOR_MEAN: objective.factor.mean().item()})
                with torch.no_grad():  # this agent's updated ratio joins the preceding agents'
                    log_ratio = step.log_probs - batch.old_log_probs[agent]
                    preceding = Preceding(
                        preceding.factor * torch.exp(log_ratio), preceding.log_ratio + log_ratio, agent
                    )
        except NonFiniteLoss as exc:
            raise self.monitor.explain(exc) from None
        finally:
            self.updates += 1
        diagnostics = self.end_iteration(context) | self.monitor.end_iteration()
        stats.add(self.update_critic(batch))
        return stats.means() | diagnostics

    def actor_step(
        self, batch: Batch, agent: int, objective: AgentObjective, incentive: Incentive | None
    ) -> ActorStep:
        """`update_actor` on the agent's batch and objective, with its incentive through the monitor."""
        obs, actions, old_log_probs = batch.obs[agent], batch.actions[agent], batch.old_log_probs[agent]

        def step(term: MonitoredIncentive | None) -> ActorStep:
            return self.update_actor(
                agent,
                obs,
                actions,
                old_log_probs,
                objective.weights,
                objective.ratio_scale,
                objective.clip,
                term,
            )

        if incentive is None:
            return step(None)
        actor, optim = self.actors[agent], self.actor_optims[agent]
        rollout = (batch.old_means[agent], batch.old_log_std[agent])
        return self.monitor.step(agent, actor, optim, self.generator, incentive, step, *rollout, obs)

    # ---- hooks: a subclass overrides what its algorithm changes -------------------------------------
    def update_order(self, batch: Batch) -> list[int]:
        """This iteration's order (cfg.algo.order: random, default, specialization)."""
        return self.agent_order()

    def agent_objective(
        self, batch: Batch, advantages: Tensor, position: int, agent: int, preceding: Preceding
    ) -> AgentObjective:
        """The surrogate of the agent at `position`; `advantages` are the batch's, normalised."""
        raise NotImplementedError

    def begin_iteration(self, batch: Batch) -> Any:
        """What this iteration's incentives share (None: no incentive); called before the first agent."""
        return None

    def incentive_for(
        self, context: Any, batch: Batch, agent: int, preceding: int | None
    ) -> Incentive | None:
        """`agent`'s incentive this iteration (`preceding`: the agent updated just before it)."""
        return None

    def end_iteration(self, context: Any) -> dict[str, float]:
        """Called after the last actor, before the critic; returns the iteration's own diagnostics."""
        return {}
