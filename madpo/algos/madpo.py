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
  precedes the incentive in every gradient step (one minibatch, the default): they are taken from there
  (a forward hook on the agent's mean network) rather than from a second forward pass and its backward.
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
from madpo.algos.base import Batch, Diverged, EnvSpec, NonFiniteLoss, Stats, register, trainable
from madpo.algos.happo import HAPPO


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
        self.iteration = 0  # updates done, for the runaway diagnosis
        self.first_seen: dict[tuple[str, int], tuple[int, float]] = {}  # (term, agent) -> (iteration, value)
        self.last_means: Tensor | None = None  # the rollout means of the current batch, [n_agents, B, da]
        self.previous: Samples | None = None  # pibar_{k-1}: last iteration's samples
        self.current: Samples | None = None
        self.stats = Stats()
        self.subset: Tensor | None = None  # the batch indices of `current`
        self.batch_obs: Tensor | None = None  # the observations of the agent being updated
        self.batch_mean: Tensor | None = None  # its actor's mean on them, from this gradient step's forward
        self.subset_mean: Tensor | None = None  # this step's rows of batch_mean at the subset, when used
        if self.reuses_batch_forward:
            for actor in self.actors:
                actor.mean_net.register_forward_hook(self._keep_batch_mean)

    def _keep_batch_mean(self, module: torch.nn.Module, inputs: tuple[Tensor, ...], output: Tensor) -> None:
        # Only a differentiable forward on exactly the whole batch of the agent being updated (PPO's loss).
        obs, batch_obs = inputs[0], self.batch_obs
        if (
            output.requires_grad
            and batch_obs is not None
            and obs.data_ptr() == batch_obs.data_ptr()
            and obs.shape == batch_obs.shape
            and obs.stride() == batch_obs.stride()
        ):
            self.batch_mean = output

    def kernel_view(self, agent: int, actions: Tensor) -> Tensor:
        """The actions the action kernels compare: clamped to the agent's box unless kernel_actions=raw."""
        if not self.executed:
            return actions
        return torch.clamp(actions, self.act_low[agent], self.act_high[agent])

    def begin_update(self, batch: Batch) -> None:
        self.stats = Stats()
        self.last_means = batch.old_means
        if self.kind == "none":
            return
        idx = divergence.subsample_indices(
            batch.state.shape[0], self.cfg.algo.divergence_samples, self.generator
        )
        self.subset = idx
        self.current = Samples(
            batch.obs[:, idx],
            batch.state[idx],
            batch.actions[:, idx],
            batch.old_means[:, idx],
            batch.old_log_std,
        )
        if self.kind == "cs":
            s, prev = self.current.state, self.previous
            self.grams_inter = divergence.state_grams(s, s, self.sigma)
            self.grams_intra = None
            if prev is not None:  # the current side's own weights are the inter term's (same states)
                grams = divergence.state_grams(s, prev.state, self.sigma)
                self.grams_intra = grams._replace(weight_pp=self.grams_inter.weight_pp)

    def begin_agent(self, agent: int, preceding: int | None, batch: Batch) -> None:
        self.agent, self.preceding_mean, self.preceding_actions = agent, None, None
        self.batch_obs, self.batch_mean = batch.obs[agent], None
        if self.kind == "none":
            return
        if self.kind == "cs" and self.previous is not None:
            # pibar_{k-1}^i's own term does not change while agent i is optimised
            self.intra_actions = self.kernel_view(agent, self.previous.actions[agent])
            self.grams_intra_agent = divergence.with_fixed_term(self.grams_intra, self.intra_actions)
        if preceding is None:
            return
        with (
            torch.no_grad()
        ):  # pibar_k^{i-1}: the preceding agent's updated policy at this iteration's states
            actor = self.actors[preceding]
            self.preceding_mean = actor(self.current.obs[preceding])
            self.preceding_log_std = actor.log_std.detach().clone()
            noise = torch.randn(self.preceding_mean.shape, generator=self.generator)
            self.preceding_actions = self.preceding_mean + torch.exp(self.preceding_log_std) * noise
        if self.kind == "cs":
            self.preceding_actions = self.kernel_view(preceding, self.preceding_actions)
            self.grams_inter_agent = divergence.with_fixed_term(self.grams_inter, self.preceding_actions)

    def current_mean(self, agent: int) -> Tensor:
        """The agent's actor mean at the subset: from this step's batch forward when there was one."""
        batch_mean, self.batch_mean = self.batch_mean, None  # one gradient step's forward serves one step
        if batch_mean is None:
            self.subset_mean = None
            return self.actors[agent](self.current.obs[agent])
        self.subset_mean = batch_mean[self.subset]
        return self.subset_mean

    def incentive_gradients(self, agent: int, incentive: Tensor) -> tuple[Tensor | None, ...]:
        """d incentive / d parameters without a backward pass through the whole batch's forward.

        When the means came from the batch forward (`current_mean`), the incentive's graph runs through
        all its rows: take the gradient at the subset's means, then carry it through a forward of the
        mean network on the subset rows alone (the same Jacobian: every layer acts row by row). The
        training step's own backward is untouched, so only this measurement's rounding changes.
        """
        subset_mean = self.subset_mean
        if subset_mean is None or not incentive.requires_grad:
            return super().incentive_gradients(agent, incentive)
        actor = self.actors[agent]
        params, net_params = trainable(actor), trainable(actor.mean_net)
        net_ids = {id(p) for p in net_params}
        others = [p for p in params if id(p) not in net_ids]  # the std parameter
        d_mean, *d_others = torch.autograd.grad(
            incentive, [subset_mean, *others], retain_graph=True, allow_unused=True
        )
        d_net: tuple[Tensor | None, ...] = (None,) * len(net_params)
        if d_mean is not None:
            rows = actor.mean_net(self.current.obs[agent])
            d_net = torch.autograd.grad(rows, net_params, grad_outputs=d_mean, allow_unused=True)
        found = dict(zip(map(id, net_params), d_net, strict=True))
        found |= dict(zip(map(id, others), d_others, strict=True))
        return tuple(found[id(p)] for p in params)

    def incentive(self, agent: int) -> Tensor | None:
        if self.kind == "none":
            return None
        actor, cur, prev = self.actors[agent], self.current, self.previous
        inter = intra = None
        if self.kind == "entropy":
            inter = actor.entropy() if self.preceding_mean is not None else None
            intra = actor.entropy() if prev is not None else None
        elif self.kind == "kl":
            mean = actor(cur.obs[agent])
            if self.preceding_mean is not None:
                inter = divergence.gaussian_kl(
                    mean, actor.log_std, self.preceding_mean, self.preceding_log_std
                ).mean()
            if prev is not None:
                intra = divergence.gaussian_kl(
                    actor(prev.obs[agent]), actor.log_std, prev.means[agent], prev.log_std[agent]
                ).mean()
        else:  # cs: reparameterised samples of the current policy at this iteration's states
            mean = self.current_mean(agent)
            noise = torch.randn(mean.shape, generator=self.generator)
            sampled = mean + torch.exp(actor.log_std) * noise
            actions = self.kernel_view(agent, sampled)
            if self.executed:  # samples outside the box give the incentive no gradient
                low, high = self.act_low[agent], self.act_high[agent]
                outside = ((sampled < low) | (sampled > high)).float().mean().item()
                self.stats.add_for_agent(agent, {M.OUTSIDE_BOX: outside})
            sides = []  # both terms in one estimator call: they share the current policy's own kernel term
            if self.preceding_actions is not None:
                sides.append((cur.state, self.preceding_actions, self.grams_inter_agent))
            if prev is not None:
                sides.append((prev.state, self.intra_actions, self.grams_intra_agent))
            if sides:
                values = divergence.conditional_cs_divergences(cur.state, actions, sides, self.sigma)
                inter = values[0] if self.preceding_actions is not None else None
                intra = values[-1] if prev is not None else None
        weighted = []  # no zero tensor to start from: one autograd node less per gradient step
        if inter is not None:
            weighted.append((self.lam / self.sigma) * inter)
            self.record(M.DIV_INTER, agent, inter.item())
        if intra is not None:
            weighted.append(((1.0 - self.lam) / self.sigma) * intra)
            self.record(M.DIV_INTRA, agent, intra.item())
        total = sum(weighted[1:], weighted[0]) if weighted else torch.zeros(())
        self.stats.add({M.INCENTIVE: total.item()})
        return total

    def record(self, term: str, agent: int, value: float) -> None:
        """Log one estimate (mean over agents and per agent); stop a raw-kernel term that runs away."""
        self.stats.add_for_agent(agent, {term: value})
        if math.isfinite(value):
            self.first_seen.setdefault((term, agent), (self.iteration, value))
        if self.kind == "cs" and not self.executed and value > self.runaway_factor * self.bound[agent]:
            raise Diverged(self.runaway(term, agent, value))

    def runaway(self, term: str, agent: int, value: float) -> str:
        """One line: how the term grew, against what actions inside the box can give, and the cure."""
        since, first = self.first_seen[(term, agent)]
        name = _term_name(term)
        means = "" if self.last_means is None else f" (action means up to {self.last_means.abs().max():.3g})"
        return (
            f"the {name} divergence of agent {agent} grew from {first:.3g} at iteration {since} to "
            f"{value:.3g}, {value / self.bound[agent]:.0f}x the "
            f"{self.bound[agent]:.3g} that executed actions can give at sigma={self.sigma:g}{means}: with "
            "algo.kernel_actions=raw "
            "the objective has no maximum; kernel_actions=executed bounds it"
        )

    def fastest_growing(self) -> str | None:
        """The logged term with the largest growth since first seen, as one clause (None before any)."""
        latest = {key: value for key, value in self.stats.values.items() if "/agent" in key}
        best = None
        for (term, agent), (since, first) in self.first_seen.items():
            values = latest.get(M.per_agent(term, agent))
            if values and math.isfinite(values[-1]):
                growth = values[-1] / first if first > 0 else math.inf
                if best is None or growth > best[0]:
                    best = (growth, term, agent, since, first, values[-1])
        if best is None:
            return None
        _, term, agent, since, first, last = best
        name = _term_name(term)
        return (
            f"the {name} divergence of agent {agent} had grown from {first:.3g} at iteration {since} "
            f"to {last:.3g}"
        )

    def end_update(self, batch: Batch) -> None:
        self.previous, self.current = self.current, None  # Algorithm 1, line 14: keep T_k, drop T_{k-1}
        self.batch_obs = self.batch_mean = self.subset_mean = None  # no graph kept past the update

    def update(self, batch: Batch) -> dict[str, float]:
        try:
            diagnostics = super().update(batch)
        except NonFiniteLoss as exc:
            cause = self.fastest_growing()
            raise NonFiniteLoss(exc.quantity, exc.value, cause) from None
        finally:
            self.iteration += 1
        return diagnostics | self.stats.means()

    def extra_state(self) -> Any:
        return None if self.previous is None else self.previous._asdict()

    def load_extra_state(self, state: Any) -> None:
        self.previous = None if state is None else Samples(**state)
