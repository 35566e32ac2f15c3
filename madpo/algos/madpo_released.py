"""MADPO as the authors' released code computes it (hwdou6677/MADPO at 0596056, a HARL fork), for comparison.

HAPPO plus, at every actor gradient step, div_coef * ((1 - lam) D_intra + lam D_inter) added to the
objective, with D the conditional CS estimator in bits. It differs from the paper (madpo.py) in what the
terms compare (docs/stack.md; docs/baselines.md):
- intra: the actor against a copy of itself one gradient step earlier. The copy is built as a separate
  actor with its own random initialisation (HARL's `old_actor`), so the very first step compares with an
  unrelated random policy; after each step it takes the actor's parameters from before the step, and it
  is kept across iterations (the first step of an iteration compares with the previous one's last).
- inter: against the agent with index i-1, whatever the update order. Agent 0 is compared with itself on
  the same samples there, a term that is zero with zero gradient, so it is left out.
- kernels: states are each agent's own (per-row standardised) observations; "actions" are the per-
  dimension log-probs of the buffered actions under each actor. One kernel width sigma for both, and
  nothing divides by sigma. The preceding agent's samples are an independent subset of its batch (the
  released code draws a separate permutation of that agent's buffer).
- The authors use the whole 4000-sample batch (algo.divergence_samples=4000; bench-divergence prints
  the bias and spread of smaller subsets against it).
The preset (conf/algo/madpo_released.yaml) also sets the released code's networks and training settings.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import torch
from torch import Tensor

from madpo import divergence
from madpo import metrics as M
from madpo.algos.base import Incentive, NonFiniteLoss, make_actor, register
from madpo.algos.happo import HAPPO
from madpo.data import Batch


class SubsetRows(NamedTuple):
    """The batch rows one iteration's released terms use, drawn once and shared by every agent's term."""

    idx: Tensor  # the agent's own samples: a subset of the batch
    preceding_idx: Tensor  # the index-(i-1) agent's samples: an independent subset


@register
class ReleasedMADPO(HAPPO):
    name = "madpo_released"

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        algo = self.cfg.algo
        self.lam, self.sigma, self.div_coef = float(algo.lam), float(algo.sigma), float(algo.div_coef)
        self.step_earlier = [make_actor(self.cfg, self.spec) for _ in self.actors]  # HARL-fork's `old_actor`

    def begin_iteration(self, batch: Batch) -> SubsetRows:
        n, size = batch.state.shape[0], self.cfg.algo.divergence_samples
        idx = divergence.subsample_indices(n, size, self.generator)
        return SubsetRows(idx, divergence.subsample_indices(n, size, self.generator))

    def incentive_for(
        self, context: SubsetRows, batch: Batch, agent: int, preceding: int | None
    ) -> ReleasedDivergence:
        return ReleasedDivergence(self, context, batch, agent)  # compares with index i-1, not `preceding`

    def update(self, batch: Batch) -> dict[str, float]:
        try:
            return super().update(batch)
        except NonFiniteLoss as exc:
            # The released objective has no maximum: log-probs of the buffered actions fall without bound
            # as the means leave them, and x div_coef that outweighs the clipped surrogate.
            largest = float(batch.old_means.abs().max())
            cause = (
                f"the released divergence term (x div_coef {self.div_coef:g}) had driven the rollout's "
                f"action means to |mean| up to {largest:.3g} against an action box of +-1"
            )
            raise NonFiniteLoss(exc.quantity, exc.value, cause) from None

    def extra_state(self) -> Any:
        return {"step_earlier": [a.state_dict() for a in self.step_earlier]}

    def load_extra_state(self, state: Any) -> None:
        for actor, saved in zip(self.step_earlier, state["step_earlier"], strict=True):
            actor.load_state_dict(saved)


class ReleasedDivergence(Incentive):
    """One agent's released term for one iteration: div_coef ((1 - lam) D_intra + lam D_inter), in bits."""

    def __init__(self, algo: ReleasedMADPO, context: SubsetRows, batch: Batch, agent: int):
        super().__init__(algo.actors[agent])
        self.algo, self.context, self.agent = algo, context, agent
        self.earlier = algo.step_earlier[agent]
        self.obs, self.actions = batch.obs[agent, context.idx], batch.actions[agent, context.idx]
        self.grams_intra = divergence.state_grams(self.obs, self.obs, algo.sigma)
        self.preceding_log_probs = None  # agent 0 has no index-(i-1) agent
        if agent > 0:
            by_index, idx = agent - 1, context.preceding_idx
            self.preceding_obs = batch.obs[by_index, idx]
            with torch.no_grad():
                self.preceding_log_probs = algo.actors[by_index].log_prob_per_dim(
                    self.preceding_obs, batch.actions[by_index, idx]
                )
            self.grams_inter = divergence.state_grams(
                self.obs, self.preceding_obs, algo.sigma, actions_q=self.preceding_log_probs
            )

    def __call__(self, batch_mean: Tensor | None) -> Tensor:
        algo = self.algo
        log_probs = self.actor.log_prob_per_dim(self.obs, self.actions)
        with torch.no_grad():
            earlier_log_probs = self.earlier.log_prob_per_dim(self.obs, self.actions)
        self.earlier.load_state_dict(self.actor.state_dict())  # this step's parameters: the next's "earlier"
        intra = divergence.conditional_cs_divergence(
            self.obs, log_probs, self.obs, earlier_log_probs, algo.sigma, state_grams=self.grams_intra
        ) / math.log(2.0)
        self.estimates = {M.DIV_INTRA: intra.item()}
        total = (1.0 - algo.lam) * intra
        if self.preceding_log_probs is not None:
            inter = divergence.conditional_cs_divergence(
                self.obs,
                log_probs,
                self.preceding_obs,
                self.preceding_log_probs,
                algo.sigma,
                state_grams=self.grams_inter,
            ) / math.log(2.0)
            self.estimates[M.DIV_INTER] = inter.item()
            total = total + algo.lam * inter
        return algo.div_coef * total
