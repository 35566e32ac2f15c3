"""MADPO: HAPPO whose per-agent objective gains the mutual policy divergence (paper Eq. 3 and 10),

    J(pi^i) = r^E + (lam / sigma) D(pi_k^i || pibar_k^{i-1}) + ((1 - lam) / sigma) D(pi_k^i || pibar_{k-1}^i),

maximised, with D the conditional Cauchy-Schwarz estimator of Eq. 11 (madpo/divergence/).

- pibar_k^{i-1}, the inter-agent side: the agent updated just before in this iteration's order (the
  first has none). Its samples at this iteration's states are, with algo.preceding_samples=fresh,
  actions drawn from its *updated* actor; with `stored`, its actions in this iteration's batch (the
  stored trajectories of Algorithm 1, line 7).
- pibar_{k-1}^i, the intra-agent side: the agent's own (state, action) samples of the previous
  iteration, kept one more iteration (Algorithm 1, line 14); the first iteration has none.
- The current policy's samples: reparameterised actions mean(o) + std * eps at the stored states (fresh
  eps each gradient step), so the gradient reaches the mean network and the std through the action
  kernels. The state kernels do not depend on the parameters: computed once per iteration.
- One subset of algo.divergence_samples batch rows per iteration serves every agent and both sides.
- incentive: cs (Eq. 11) | kl (closed-form Gaussian KL, same states, same weights) | entropy (the
  policy entropy in place of each divergence) | none (exactly HAPPO without its entropy bonus).
- kernel_actions=executed (default) clamps every sample to the action box before the kernels compare
  it: with raw actions the objective has no maximum (far apart, the estimate grows like d^2 / sigma^2)
  and at a small sigma the agents' means run apart until the loss is nan (tests/test_runaway.py).
- Beyond the paper (docs/baselines.md): state_sigma and action_sigma (default sigma), incentive_coef
  and incentive_target (madpo/algos/monitor.py), which scale the term without moving the kernels.

The incentive monitor (madpo/algos/monitor.py) logs what the term weighs in each update and stops a
raw-kernel term that runs away; the authors' released code is algo=madpo_released.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
from torch import Tensor

from madpo import divergence
from madpo import metrics as M
from madpo.algos.base import Incentive, register
from madpo.algos.happo import HAPPO
from madpo.data import Batch, EnvSpec


class Samples(NamedTuple):
    """A subset of one iteration's batch: what MADPO keeps of it for the next iteration."""

    obs: Tensor  # [n_agents, n, obs_dim]
    state: Tensor  # [n, state_dim]
    actions: Tensor  # [n_agents, n, act_dim]
    means: Tensor  # [n_agents, n, act_dim] rollout policy means (for incentive=kl)
    log_std: Tensor  # [n_agents, act_dim]


class DivergenceInputs(NamedTuple):
    """One iteration's inputs to the divergence, built once and shared by every agent's term: the batch
    subset, its rows and the state kernels over it."""

    current: Samples  # this iteration's subset
    subset: Tensor  # its batch rows
    rollout_means: Tensor  # [n_agents, B, act_dim] the whole batch's, for the runaway diagnosis
    grams_inter: divergence.StateGrams | None  # cs: the subset's states against themselves
    grams_intra: divergence.StateGrams | None  # cs: against the previous iteration's (None in the first)


class Side(NamedTuple):
    """A fixed policy the current one is compared with: samples at states, and its Gaussian (for kl)."""

    state: Tensor  # [n, state_dim]
    actions: Tensor  # [n, act_dim] (clamped to the box with executed kernels)
    grams: divergence.StateGrams | None  # cs: the state weights with this side's own term cached
    mean: Tensor | None = None  # [n, act_dim]
    log_std: Tensor | None = None  # [act_dim]
    obs: Tensor | None = None  # [n, obs_dim] the agent's own observations at those states (intra, kl)


def box(spec: EnvSpec) -> tuple[list[list[float]], list[list[float]]]:
    """Every agent's action box (low, high), [n_agents][act_dim]; [-1, 1] where the spec gives none."""
    if spec.act_low is None or spec.act_high is None:
        return [[-1.0] * spec.act_dim] * spec.n_agents, [[1.0] * spec.act_dim] * spec.n_agents
    return spec.act_low, spec.act_high


def box_bound(low: list[float], high: list[float], sigma: float) -> float:
    """The largest Eq. 11 estimate actions inside the box can give at action kernel width sigma: each
    within-side log is <= 0 and each cross kernel mean >= exp(-r^2 / 2 sigma^2), r the box's diagonal."""
    return sum((h - lo) ** 2 for lo, h in zip(low, high, strict=True)) / sigma**2


@register
class MADPO(HAPPO):
    name = "madpo"

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        algo = self.cfg.algo
        self.kind, self.lam, self.sigma = algo.incentive, float(algo.lam), float(algo.sigma)
        self.state_sigma = float(algo.state_sigma if algo.state_sigma is not None else algo.sigma)
        self.action_sigma = float(algo.action_sigma if algo.action_sigma is not None else algo.sigma)
        self.executed, self.stored = algo.kernel_actions == "executed", algo.preceding_samples == "stored"
        low, high = box(self.spec)
        self.low, self.high = torch.tensor(low), torch.tensor(high)  # [n_agents, act_dim]
        self.bound = [box_bound(lo, hi, self.action_sigma) for lo, hi in zip(low, high, strict=True)]
        self.previous: Samples | None = None  # pibar_{k-1}: last iteration's samples (checkpointed)

    def kernel_view(self, agent: int, actions: Tensor) -> Tensor:
        """The actions the action kernels compare: clamped to the agent's box unless kernel_actions=raw."""
        return torch.clamp(actions, self.low[agent], self.high[agent]) if self.executed else actions

    def begin_iteration(self, batch: Batch) -> DivergenceInputs | None:
        if self.kind == "none":
            return None
        idx = divergence.subsample_indices(
            batch.state.shape[0], self.cfg.algo.divergence_samples, self.generator
        )
        current = Samples(
            batch.obs[:, idx],
            batch.state[idx],
            batch.actions[:, idx],
            batch.old_means[:, idx],
            batch.old_log_std,
        )
        grams_inter = grams_intra = None
        if self.kind == "cs":
            s, prev = current.state, self.previous
            grams_inter = divergence.state_grams(s, s, self.state_sigma)
            if prev is not None:  # the current side's own weights are the inter term's (same states)
                grams = divergence.state_grams(s, prev.state, self.state_sigma)
                grams_intra = grams._replace(weight_pp=grams_inter.weight_pp)
        return DivergenceInputs(current, idx, batch.old_means, grams_inter, grams_intra)

    def incentive_for(
        self, context: DivergenceInputs | None, batch: Batch, agent: int, preceding: int | None
    ) -> MutualDivergence | None:
        if context is None:
            return None
        cur, prev = context.current, self.previous
        inter = intra = None
        if preceding is not None:
            if self.stored:  # Algorithm 1, line 7: its actions in this iteration's batch
                actions, mean, log_std = cur.actions[preceding], cur.means[preceding], cur.log_std[preceding]
            else:  # samples of its updated actor at this iteration's states
                with torch.no_grad():
                    actor = self.actors[preceding]
                    mean, log_std = actor(cur.obs[preceding]), actor.log_std.detach().clone()
                    actions = mean + torch.exp(log_std) * torch.randn(mean.shape, generator=self.generator)
            inter = self._side(context.grams_inter, preceding, cur.state, actions, mean, log_std)
        if prev is not None:
            obs, mean, log_std = prev.obs[agent], prev.means[agent], prev.log_std[agent]
            intra = self._side(
                context.grams_intra, agent, prev.state, prev.actions[agent], mean, log_std, obs
            )
        return MutualDivergence(self, context, agent, inter, intra)

    def _side(
        self,
        grams: divergence.StateGrams | None,
        agent: int,
        state: Tensor,
        actions: Tensor,
        mean: Tensor,
        log_std: Tensor,
        obs: Tensor | None = None,
    ) -> Side:
        """A fixed side of `agent`'s actions; for cs its own kernel term is cached (it does not change)."""
        if self.kind == "cs":
            actions = self.kernel_view(agent, actions)
            grams = divergence.with_fixed_term(grams, actions, self.action_sigma)
        return Side(state, actions, grams, mean, log_std, obs)

    def end_iteration(self, context: DivergenceInputs | None) -> dict[str, float]:
        self.previous = None if context is None else context.current  # line 14: keep T_k, drop T_{k-1}
        return {}

    def extra_state(self) -> Any:
        return None if self.previous is None else self.previous._asdict()

    def load_extra_state(self, state: Any) -> None:
        self.previous = None if state is None else Samples(**state)


class MutualDivergence(Incentive):
    """One agent's incentive for one iteration: (lam / sigma) D_inter + ((1 - lam) / sigma) D_intra."""

    def __init__(
        self, algo: MADPO, context: DivergenceInputs, agent: int, inter: Side | None, intra: Side | None
    ):
        super().__init__(algo.actors[agent])
        self.algo, self.context, self.agent, self.inter, self.intra = algo, context, agent, inter, intra
        if algo.kind == "cs" and not algo.executed:
            self.bound = algo.bound[agent]

    def bound_reason(self) -> str:
        return (
            f"executed actions can give at sigma={self.algo.action_sigma:g} (action means up to "
            f"{self.context.rollout_means.abs().max():.3g}): with algo.kernel_actions=raw the objective has "
            "no maximum; kernel_actions=executed bounds it"
        )

    def __call__(self, batch_mean: Tensor | None) -> Tensor:
        algo, actor, obs = self.algo, self.actor, self.context.current.obs[self.agent]
        if algo.kind == "entropy":
            entropy = actor.entropy()
            inter, intra = (None if side is None else entropy for side in (self.inter, self.intra))
        elif algo.kind == "kl":
            inter, intra = self._kl(actor(obs))
        else:
            inter, intra = self._cs(self.means(obs, batch_mean, self.context.subset))
        self.estimates, weighted = {}, []
        for name, value, weight in ((M.DIV_INTER, inter, algo.lam), (M.DIV_INTRA, intra, 1.0 - algo.lam)):
            if value is not None:
                self.estimates[name] = value.item()
                weighted.append((weight / algo.sigma) * value)
        return sum(weighted[1:], weighted[0]) if weighted else torch.zeros(())

    def _kl(self, mean: Tensor) -> tuple[Tensor | None, Tensor | None]:
        actor, inter, intra = self.actor, self.inter, self.intra
        if inter is not None:
            inter = divergence.gaussian_kl(mean, actor.log_std, inter.mean, inter.log_std).mean()
        if intra is not None:
            intra = divergence.gaussian_kl(actor(intra.obs), actor.log_std, intra.mean, intra.log_std).mean()
        return inter, intra

    def _cs(self, mean: Tensor) -> tuple[Tensor | None, Tensor | None]:
        """Eq. 11 on reparameterised samples of the current policy at this iteration's states."""
        algo, agent, state = self.algo, self.agent, self.context.current.state
        sampled = mean + torch.exp(self.actor.log_std) * torch.randn(mean.shape, generator=algo.generator)
        if algo.executed:  # samples outside the box give the incentive no gradient
            outside = (sampled < algo.low[agent]) | (sampled > algo.high[agent])
            self.diagnostics = {M.OUTSIDE_BOX: outside.float().mean().item()}
        sides = [side for side in (self.inter, self.intra) if side is not None]
        if not sides:
            return None, None
        values = divergence.conditional_cs_divergences(
            state,
            algo.kernel_view(agent, sampled),
            [(side.state, side.actions, side.grams) for side in sides],
            algo.action_sigma,
            state_sigma=algo.state_sigma,
        )
        return (values[0] if self.inter else None), (values[-1] if self.intra else None)
