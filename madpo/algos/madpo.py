"""MADPO: HAPPO whose per-agent objective gains the mutual policy divergence of Eq. 3 / Eq. 10,

    J(pi^i) = r^E + (lam / sigma) D(pi_k^i || pibar_k^{i-1}) + ((1 - lam) / sigma) D(pi_k^i || pibar_{k-1}^i),

maximised, with D the conditional Cauchy-Schwarz estimator of Eq. 11 (madpo/divergence.py).

- Preceding agent i-1: the agent updated just before in this iteration's order (the first has no inter
  term). Its samples: actions drawn from its *updated* actor at this iteration's states (no gradient).
- Previous policy pibar_{k-1}^i: the agent's own (state, action) samples from the previous iteration,
  kept one more iteration (Algorithm 1, line 14); the first iteration has no intra term.
- Gradient choice: the current policy's samples are reparameterised actions mean(o) + std * eps at the
  stored states (fresh eps each gradient step), so the gradient reaches the mean network and log-std
  through the action Gram matrices. The state Grams (global state, the same space for every agent) do not
  depend on the parameters and are computed once per iteration per pair of sample sets.
- One subset of `divergence_samples` batch indices per iteration (drawn with the algorithm's generator)
  serves every agent and both terms. The fixed policy's own kernel term of each pairing is computed once
  per agent (`divergence.with_fixed_term`, which reuses the iteration's state Grams), and an agent's
  inter and intra terms are estimated in one call (`divergence.conditional_cs_divergences`), which
  computes the current policy's own kernel term once for both.
- The current policy's means at the subset are rows of PPO's forward pass on the whole batch, which
  precedes the incentive in every gradient step (one minibatch, the default): the actor update hands
  that forward's means to the term, which takes its rows rather than running a second forward pass
  and its backward.
- Per iteration, `begin_iteration` draws the subset and its state Grams (an `Iteration`); per agent,
  `extra_term` builds a `MutualDivergence` holding the fixed sides it compares against; the actor
  update calls it at every gradient step. Only the previous iteration's samples persist (`previous`).
- incentive: cs (Eq. 11) | kl (closed-form Gaussian KL at the same states, same weights) | entropy (the
  policy entropy in place of each divergence, same weights) | none (exactly HAPPO).
- kernel_actions: executed (default) | raw. The action kernels compare the actions the environment
  executes: every sample (reparameterised or fixed) clamped to the agent's action box. With raw actions
  the objective has no maximum: far apart, the cross kernel means fall like exp(-d^2 / 2 sigma^2), so
  the estimate grows like d^2 / sigma^2 and its gradient like d / sigma^2, without bound, while the
  clipped surrogate's pull stays bounded and the environment sees the same saturated controls. At a
  small sigma the inter-agent term then pushes agents' means apart by tens of action ranges within
  40 iterations, HAPPO's factor underflows to 0 and an overflowing ratio makes the loss nan
  (tests/test_madpo.py reproduces it). Inside the box the estimate is at most sum_d (high_d -
  low_d)^2 / sigma^2 (`box_bound`), and a sample outside the box contributes no gradient.
- Runaway: a raw-kernel term above `runaway_factor` x that bound ends the run with a one-line diagnosis
  (the term, the agent, its growth and the action means); so does a non-finite loss, with the term
  that grew most named beside it.
- Logged per iteration and per agent (metrics.per_agent): the inter and intra estimates, and on each
  agent's first gradient step the incentive's share of the actor loss and its gradient-norm ratio to
  the surrogate (algos/base.py incentive_strength); with executed kernels also the share of the current
  policy's samples outside the box (near 1 the incentive is saturated: at its bound, with no gradient).
- The authors' released code is a separate algorithm: algo=madpo_released (madpo_released.py).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import torch
from torch import Tensor

from madpo import divergence
from madpo import metrics as M
from madpo.algos.base import Diverged, ExtraTerm, NonFiniteLoss, Stats, register, trainable
from madpo.algos.happo import HAPPO
from madpo.data import Batch, EnvSpec


class Samples(NamedTuple):
    """A subset of one iteration's batch: what MADPO keeps of it for the next iteration."""

    obs: Tensor  # [n_agents, n, obs_dim]
    state: Tensor  # [n, state_dim]
    actions: Tensor  # [n_agents, n, act_dim]
    means: Tensor  # [n_agents, n, act_dim] rollout policy means (for incentive=kl)
    log_std: Tensor  # [n_agents, act_dim]


def box(spec: EnvSpec) -> tuple[list[list[float]], list[list[float]]]:
    """Every agent's action box (low, high), [n_agents][act_dim]; [-1, 1] where the spec gives none."""
    if spec.act_low is None or spec.act_high is None:
        return [[-1.0] * spec.act_dim] * spec.n_agents, [[1.0] * spec.act_dim] * spec.n_agents
    return spec.act_low, spec.act_high


def box_bound(low: list[float], high: list[float], sigma: float) -> float:
    """The largest Eq. 11 estimate that actions inside the box [low, high] can give at kernel width sigma.

    Each within-side log is <= 0 and each cross kernel mean is >= exp(-r^2 / 2 sigma^2) with r^2 =
    sum_d (high_d - low_d)^2 the box's squared diagonal, so D <= r^2 / sigma^2.
    """
    return sum((h - lo) ** 2 for lo, h in zip(low, high, strict=True)) / sigma**2


def _term_name(term: str) -> str:
    return "inter-agent" if term == M.DIV_INTER else "intra-agent"


class Iteration(NamedTuple):
    """What every agent's term shares within one iteration."""

    stats: Stats  # the divergence diagnostics, merged into the iteration's
    rollout_means: Tensor  # [n_agents, B, act_dim] the batch's rollout means, for the runaway diagnosis
    current: Samples | None  # this iteration's subset (None with incentive=none)
    subset: Tensor | None  # its batch indices
    grams_inter: divergence.StateGrams | None  # cs: the subset's states against themselves
    grams_intra: divergence.StateGrams | None  # cs: against the previous iteration's (None in the first)


class PrecedingPolicy(NamedTuple):
    """pibar_k^{i-1}: the preceding agent's updated policy at this iteration's states (no gradient)."""

    mean: Tensor  # [n, act_dim]
    log_std: Tensor  # [act_dim]
    actions: Tensor  # [n, act_dim] samples of it (clamped to its box for cs with executed kernels)
    grams: divergence.StateGrams | None  # cs: the inter Grams with this side's own kernel term


class PreviousPolicy(NamedTuple):
    """pibar_{k-1}^i: the agent's own samples of the previous iteration, as the cs estimator compares them."""

    state: Tensor  # [n, state_dim] the previous iteration's states
    actions: Tensor  # [n, act_dim] (clamped to the agent's box with executed kernels)
    grams: divergence.StateGrams  # the intra Grams with this side's own kernel term


@register
class MADPO(HAPPO):
    name = "madpo"
    reuses_batch_forward = True  # take the incentive's means from PPO's forward (see the module docstring)

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        algo = self.cfg.algo
        self.kind, self.lam, self.sigma = algo.incentive, float(algo.lam), float(algo.sigma)
        self.executed = algo.kernel_actions == "executed"
        self.runaway_factor = float(algo.runaway_factor)
        low, high = box(self.spec)
        self.act_low, self.act_high = torch.tensor(low), torch.tensor(high)  # [n_agents, act_dim]
        self.bound = [box_bound(lo, hi, self.sigma) for lo, hi in zip(low, high, strict=True)]
        self.previous: Samples | None = None  # pibar_{k-1}: last iteration's samples (checkpointed)
        # for the diagnoses only: updates done; each term's first finite and latest estimate per agent
        self.iteration = 0
        self.first_seen: dict[tuple[str, int], tuple[int, float]] = {}  # (term, agent) -> (iteration, value)
        self.latest: dict[tuple[str, int], float] = {}

    def kernel_view(self, agent: int, actions: Tensor) -> Tensor:
        """The actions the action kernels compare: clamped to the agent's box unless kernel_actions=raw."""
        if not self.executed:
            return actions
        return torch.clamp(actions, self.act_low[agent], self.act_high[agent])

    def begin_iteration(self, batch: Batch) -> Iteration:
        if self.kind == "none":
            return Iteration(Stats(), batch.old_means, None, None, None, None)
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
            grams_inter = divergence.state_grams(s, s, self.sigma)
            if prev is not None:  # the current side's own weights are the inter term's (same states)
                grams = divergence.state_grams(s, prev.state, self.sigma)
                grams_intra = grams._replace(weight_pp=grams_inter.weight_pp)
        return Iteration(Stats(), batch.old_means, current, idx, grams_inter, grams_intra)

    def extra_term(
        self, context: Iteration, batch: Batch, agent: int, preceding: int | None
    ) -> MutualDivergence | None:
        if self.kind == "none":
            return None
        previous = None
        if self.kind == "cs" and self.previous is not None:
            # pibar_{k-1}^i's own term does not change while agent i is optimised
            actions = self.kernel_view(agent, self.previous.actions[agent])
            grams = divergence.with_fixed_term(context.grams_intra, actions)
            previous = PreviousPolicy(self.previous.state, actions, grams)
        inter = None
        if preceding is not None:
            with torch.no_grad():
                actor = self.actors[preceding]
                mean = actor(context.current.obs[preceding])
                log_std = actor.log_std.detach().clone()
                noise = torch.randn(mean.shape, generator=self.generator)
                actions = mean + torch.exp(log_std) * noise
            grams = None
            if self.kind == "cs":
                actions = self.kernel_view(preceding, actions)
                grams = divergence.with_fixed_term(context.grams_inter, actions)
            inter = PrecedingPolicy(mean, log_std, actions, grams)
        return MutualDivergence(self, context, agent, inter, previous)

    def end_iteration(self, context: Iteration) -> dict[str, float]:
        self.previous = context.current  # Algorithm 1, line 14: keep T_k, drop T_{k-1}
        return context.stats.means()

    def record(self, context: Iteration, term: str, agent: int, value: float) -> None:
        """Log one estimate (mean over agents and per agent); stop a raw-kernel term that runs away."""
        context.stats.add_for_agent(agent, {term: value})
        self.latest[(term, agent)] = value
        if math.isfinite(value):
            self.first_seen.setdefault((term, agent), (self.iteration, value))
        if self.kind == "cs" and not self.executed and value > self.runaway_factor * self.bound[agent]:
            raise Diverged(self.runaway(context, term, agent, value))

    def runaway(self, context: Iteration, term: str, agent: int, value: float) -> str:
        """One line: how the term grew, against what actions inside the box can give, and the cure."""
        since, first = self.first_seen[(term, agent)]
        name = _term_name(term)
        means = f" (action means up to {context.rollout_means.abs().max():.3g})"
        return (
            f"the {name} divergence of agent {agent} grew from {first:.3g} at iteration {since} to "
            f"{value:.3g}, {value / self.bound[agent]:.0f}x the "
            f"{self.bound[agent]:.3g} that executed actions can give at sigma={self.sigma:g}{means}: with "
            "algo.kernel_actions=raw "
            "the objective has no maximum; kernel_actions=executed bounds it"
        )

    def fastest_growing(self) -> str | None:
        """The logged term with the largest growth since first seen, as one clause (None before any)."""
        best = None
        for (term, agent), (since, first) in self.first_seen.items():
            last = self.latest[(term, agent)]
            if math.isfinite(last):
                growth = last / first if first > 0 else math.inf
                if best is None or growth > best[0]:
                    best = (growth, term, agent, since, first, last)
        if best is None:
            return None
        _, term, agent, since, first, last = best
        name = _term_name(term)
        return (
            f"the {name} divergence of agent {agent} had grown from {first:.3g} at iteration {since} "
            f"to {last:.3g}"
        )

    def update(self, batch: Batch) -> dict[str, float]:
        try:
            return super().update(batch)
        except NonFiniteLoss as exc:
            raise NonFiniteLoss(exc.quantity, exc.value, self.fastest_growing()) from None
        finally:
            self.iteration += 1

    def extra_state(self) -> Any:
        return None if self.previous is None else self.previous._asdict()

    def load_extra_state(self, state: Any) -> None:
        self.previous = None if state is None else Samples(**state)


class MutualDivergence(ExtraTerm):
    """One agent's incentive for one iteration: (lam / sigma) D_inter + ((1 - lam) / sigma) D_intra."""

    def __init__(
        self,
        algo: MADPO,
        context: Iteration,
        agent: int,
        preceding: PrecedingPolicy | None,
        previous: PreviousPolicy | None,
    ):
        super().__init__(algo.actors[agent])
        self.algo, self.context, self.agent = algo, context, agent
        # pibar_{k-1}^i as the cs estimator compares it; kl and entropy read the previous samples directly
        self.preceding, self.previous_side, self.samples_before = preceding, previous, algo.previous
        self.subset_mean: Tensor | None = None  # the last call's rows of the batch forward, when used

    def __call__(self, batch_mean: Tensor | None) -> Tensor:
        algo, kind = self.algo, self.algo.kind
        if kind == "entropy":
            inter = self.actor.entropy() if self.preceding is not None else None
            intra = self.actor.entropy() if self.samples_before is not None else None
        elif kind == "kl":
            inter, intra = self._kl()
        else:
            inter, intra = self._cs(batch_mean)
        weighted = []  # no zero tensor to start from: one autograd node less per gradient step
        if inter is not None:
            weighted.append((algo.lam / algo.sigma) * inter)
            algo.record(self.context, M.DIV_INTER, self.agent, inter.item())
        if intra is not None:
            weighted.append(((1.0 - algo.lam) / algo.sigma) * intra)
            algo.record(self.context, M.DIV_INTRA, self.agent, intra.item())
        total = sum(weighted[1:], weighted[0]) if weighted else torch.zeros(())
        self.context.stats.add({M.INCENTIVE: total.item()})
        return total

    def _kl(self) -> tuple[Tensor | None, Tensor | None]:
        """Closed-form Gaussian KLs at the same states as the cs estimate."""
        actor, agent, cur, prev = self.actor, self.agent, self.context.current, self.samples_before
        mean = actor(cur.obs[agent])
        inter = intra = None
        if self.preceding is not None:
            p = self.preceding
            inter = divergence.gaussian_kl(mean, actor.log_std, p.mean, p.log_std).mean()
        if prev is not None:
            intra = divergence.gaussian_kl(
                actor(prev.obs[agent]), actor.log_std, prev.means[agent], prev.log_std[agent]
            ).mean()
        return inter, intra

    def _cs(self, batch_mean: Tensor | None) -> tuple[Tensor | None, Tensor | None]:
        """Eq. 11 on reparameterised samples of the current policy at this iteration's states."""
        algo, actor, agent, cur = self.algo, self.actor, self.agent, self.context.current
        if batch_mean is None or not algo.reuses_batch_forward:
            self.subset_mean = None
            mean = actor(cur.obs[agent])
        else:
            mean = self.subset_mean = batch_mean[self.context.subset]
        noise = torch.randn(mean.shape, generator=algo.generator)
        sampled = mean + torch.exp(actor.log_std) * noise
        actions = algo.kernel_view(agent, sampled)
        if algo.executed:  # samples outside the box give the incentive no gradient
            low, high = algo.act_low[agent], algo.act_high[agent]
            outside = ((sampled < low) | (sampled > high)).float().mean().item()
            self.context.stats.add_for_agent(agent, {M.OUTSIDE_BOX: outside})
        sides = []  # both terms in one estimator call: they share the current policy's own kernel term
        if self.preceding is not None:
            sides.append((cur.state, self.preceding.actions, self.preceding.grams))
        if self.previous_side is not None:
            sides.append(self.previous_side)
        if not sides:
            return None, None
        values = divergence.conditional_cs_divergences(cur.state, actions, sides, algo.sigma)
        inter = values[0] if self.preceding is not None else None
        intra = values[-1] if self.previous_side is not None else None
        return inter, intra

    def gradients(self, value: Tensor) -> tuple[Tensor | None, ...]:
        """d value / d parameters without a backward pass through the whole batch's forward.

        When the means came from the batch forward, the term's graph runs through all its rows: take the
        gradient at the subset's means, then carry it through a forward of the mean network on the subset
        rows alone (the same Jacobian: every layer acts row by row). The training step's own backward is
        untouched, so only this measurement's rounding changes.
        """
        subset_mean = self.subset_mean
        if subset_mean is None or not value.requires_grad:
            return super().gradients(value)
        actor = self.actor
        params, net_params = trainable(actor), trainable(actor.mean_net)
        net_ids = {id(p) for p in net_params}
        others = [p for p in params if id(p) not in net_ids]  # the std parameter
        d_mean, *d_others = torch.autograd.grad(
            value, [subset_mean, *others], retain_graph=True, allow_unused=True
        )
        d_net: tuple[Tensor | None, ...] = (None,) * len(net_params)
        if d_mean is not None:
            rows = actor.mean_net(self.context.current.obs[self.agent])
            d_net = torch.autograd.grad(rows, net_params, grad_outputs=d_mean, allow_unused=True)
        found = dict(zip(map(id, net_params), d_net, strict=True))
        found |= dict(zip(map(id, others), d_others, strict=True))
        return tuple(found[id(p)] for p in params)
