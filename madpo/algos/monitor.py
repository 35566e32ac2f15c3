"""The incentive monitor: what an intrinsic term weighs in each agent's update, and why a run broke.

It wraps any `Incentive` (madpo/algos/base.py), so the actor step stays PPO's step and the algorithms say
only what their term is. Per iteration and per agent it logs (metric names in madpo/metrics.py):

- on every gradient step, the norm of the term's gradient over the surrogate's (the objective without
  the term, entropy bonus included), both before clipping: their mean and the largest over the update;
- every `algo.effect_every` updates (0: never), the effect of the term on the update itself: the agent's
  update is repeated without the term from the same start (parameters, optimiser state and random
  generator), and the two parameter steps are compared, |with - without| / |without|, as are the two
  updated policies, KL(without || with) / KL(rollout || with) on the agent's batch. Then the state
  reached with the term is put back, so training goes on exactly as it would without the measurement;
- the term's estimates and diagnostics (e.g. MADPO's inter- and intra-agent divergences);
- the coefficient that scales the term: algo.incentive_coef, or, with algo.incentive_target = rho, the
  one that makes the term's gradient norm rho times the surrogate's on the agent's first gradient step
  of the iteration (bounded to [COEF_LOW, COEF_HIGH]).

Runaway: an estimate above `algo.runaway_factor` times the incentive's own bound (the most its samples
can give, when it has one) ends the run with a one-line diagnosis; so does a non-finite loss, with the
estimate that grew most named beside it.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable

import torch
from omegaconf import DictConfig
from torch import Tensor, nn

from madpo import metrics as M
from madpo.algos.base import ActorStep, Diverged, Incentive, NonFiniteLoss, Stats, trainable
from madpo.divergence import gaussian_kl
from madpo.nets import GaussianActor

COEF_LOW, COEF_HIGH = 1e-4, 1e4  # the range incentive_target may set the coefficient in
ESTIMATE_NAMES = {M.DIV_INTER: "inter-agent divergence", M.DIV_INTRA: "intra-agent divergence"}


def global_norm(grads: tuple[Tensor | None, ...]) -> float:
    return math.sqrt(sum(float(g.square().sum()) for g in grads if g is not None))


def flat_parameters(actor: nn.Module) -> Tensor:
    return torch.cat([p.detach().reshape(-1) for p in trainable(actor)])


class IncentiveMonitor:
    """One per algorithm: measures every agent's incentive, iteration after iteration."""

    def __init__(self, algo: DictConfig):
        self.effect_every = int(algo.get("effect_every", 0))
        self.coef = float(algo.get("incentive_coef", 1.0))
        target = algo.get("incentive_target", None)
        self.target = None if target is None else float(target)
        self.runaway_factor = float(algo.get("runaway_factor", math.inf))
        self.stats = Stats()
        self.iteration = 0
        self.effect_due = False
        # for the diagnoses: each estimate's first finite and latest value per agent
        self.first_seen: dict[tuple[str, int], tuple[int, float]] = {}
        self.latest: dict[tuple[str, int], float] = {}
        self.steps_without: dict[
            int, Tensor
        ] = {}  # each agent's parameters after the update without the term

    def begin_iteration(self, iteration: int) -> None:
        self.stats, self.iteration = Stats(), iteration
        self.effect_due = self.effect_every > 0 and iteration % self.effect_every == 0
        self.steps_without = {}

    def end_iteration(self) -> dict[str, float]:
        return self.stats.means()

    def step(
        self,
        agent: int,
        actor: GaussianActor,
        optim: torch.optim.Optimizer,
        generator: torch.Generator,
        incentive: Incentive,
        actor_step: Callable[[MonitoredIncentive | None], ActorStep],
        rollout_mean: Tensor,
        rollout_log_std: Tensor,
        obs: Tensor,
    ) -> ActorStep:
        """`actor_step(term)` (the agent's update with that term) with `incentive` monitored, and on effect
        iterations also without it from the same start."""
        monitored = MonitoredIncentive(self, incentive, agent)
        if not self.effect_due:
            return actor_step(monitored)
        start = _Snapshot(actor, optim, generator)
        with_term = actor_step(monitored)
        reached = _Snapshot(actor, optim, generator)
        step_with = flat_parameters(actor) - start.parameters
        with torch.no_grad():
            mean_with, log_std_with = actor(obs), actor.log_std
        start.restore(actor, optim, generator)
        actor_step(None)
        self.steps_without[agent] = flat_parameters(actor)
        step_without = self.steps_without[agent] - start.parameters
        with torch.no_grad():
            mean_without, log_std_without = actor(obs), actor.log_std
            kl_between = gaussian_kl(mean_without, log_std_without, mean_with, log_std_with).mean()
            kl_own = gaussian_kl(rollout_mean, rollout_log_std, mean_with, log_std_with).mean()
        reached.restore(actor, optim, generator)
        size = float(step_without.norm())
        effect = float((step_with - step_without).norm()) / size if size > 0 else math.inf
        effect_kl = float(kl_between) / float(kl_own) if float(kl_own) > 0 else math.inf
        self.stats.add_for_agent(agent, {M.INCENTIVE_EFFECT: effect, M.INCENTIVE_EFFECT_KL: effect_kl})
        return with_term

    def record(self, agent: int, incentive: Incentive) -> None:
        """Log one call's estimates; stop the run when one has run away past the incentive's bound."""
        bound = incentive.bound
        for name, value in incentive.estimates.items():
            self.stats.add_for_agent(agent, {name: value})
            self.latest[(name, agent)] = value
            if math.isfinite(value):
                self.first_seen.setdefault((name, agent), (self.iteration, value))
            if bound is not None and value > self.runaway_factor * bound:
                since, first = self.first_seen[(name, agent)]
                raise Diverged(
                    f"the {ESTIMATE_NAMES.get(name, name)} of agent {agent} grew from {first:.3g} at "
                    f"iteration {since} to {value:.3g}, {value / bound:.0f}x the {bound:.3g} that "
                    f"{incentive.bound_reason()}"
                )

    def explain(self, exc: NonFiniteLoss) -> NonFiniteLoss:
        """`exc` with the estimate that grew most since first seen named as its cause (when there is one)."""
        best = None
        for (name, agent), (since, first) in self.first_seen.items():
            last = self.latest[(name, agent)]
            if math.isfinite(last):
                growth = last / first if first > 0 else math.inf
                if best is None or growth > best[0]:
                    best = (growth, name, agent, since, first, last)
        if best is None:
            return exc
        _, name, agent, since, first, last = best
        cause = (
            f"the {ESTIMATE_NAMES.get(name, name)} of agent {agent} had grown from {first:.3g} at "
            f"iteration {since} to {last:.3g}"
        )
        return NonFiniteLoss(exc.quantity, exc.value, cause)


class MonitoredIncentive:
    """One agent's incentive as the actor step sees it: call it for the weighted term, then `measure()`
    after the backward pass of the loss it entered."""

    def __init__(self, monitor: IncentiveMonitor, incentive: Incentive, agent: int):
        self.monitor, self.incentive, self.agent = monitor, incentive, agent
        self.coef: float | None = None if monitor.target is not None else monitor.coef
        # False when incentive_target met a term without gradient (e.g. the first agent's first iteration,
        # with no policy to diverge from yet, or a weight of 0): the bound it then takes multiplies zero
        self.coef_logged = True
        self.term_grads: tuple[Tensor | None, ...] = ()
        self.ratios: list[float] = []

    def __call__(self, surrogate_loss: Tensor, batch_mean: Tensor | None) -> Tensor:
        """The weighted term to subtract from `surrogate_loss` (`batch_mean`: as `Incentive.__call__`)."""
        monitor, incentive = self.monitor, self.incentive
        term = incentive(batch_mean)
        monitor.record(self.agent, incentive)
        monitor.stats.add_for_agent(self.agent, incentive.diagnostics)
        grads = incentive.gradients(term)
        if self.coef is None:  # incentive_target: set once, on the first step
            surrogate_grads = torch.autograd.grad(
                surrogate_loss, trainable(incentive.actor), retain_graph=True, allow_unused=True
            )
            norm_term, norm_surrogate = global_norm(grads), global_norm(surrogate_grads)
            wanted = monitor.target * norm_surrogate / norm_term if norm_term > 0 else COEF_HIGH
            self.coef = min(max(wanted, COEF_LOW), COEF_HIGH)
            self.coef_logged = norm_term > 0
        if self.coef != 1.0:
            term = self.coef * term
            grads = tuple(None if g is None else self.coef * g for g in grads)
        self.term_grads = grads
        monitor.stats.add({M.INCENTIVE: term.item()})
        if self.coef_logged:
            monitor.stats.add_for_agent(self.agent, {M.INCENTIVE_COEF: self.coef})
        return term

    def measure(self) -> None:
        """After the backward pass of (surrogate - term): p.grad + the term's gradient is the surrogate's."""
        params = trainable(self.incentive.actor)
        surrogate_grads = tuple(
            None if p.grad is None else p.grad if g is None else p.grad + g
            for p, g in zip(params, self.term_grads, strict=True)
        )
        norm_surrogate, norm_term = global_norm(surrogate_grads), global_norm(self.term_grads)
        self.ratios.append(norm_term / norm_surrogate if norm_surrogate > 0 else math.inf)

    def finish(self) -> None:
        """Log the update's gradient ratios (called once the agent's update is done)."""
        if self.ratios:
            self.monitor.stats.add_for_agent(
                self.agent,
                {
                    M.INCENTIVE_GRAD_RATIO: sum(self.ratios) / len(self.ratios),
                    M.INCENTIVE_GRAD_RATIO_MAX: max(self.ratios),
                },
            )


class _Snapshot:
    """An agent's actor, its optimiser and the random generator, to be put back exactly."""

    def __init__(self, actor: nn.Module, optim: torch.optim.Optimizer, generator: torch.Generator):
        self.actor = copy.deepcopy(actor.state_dict())
        self.optim = copy.deepcopy(optim.state_dict())
        self.generator = generator.get_state()
        self.parameters = flat_parameters(actor)

    def restore(self, actor: nn.Module, optim: torch.optim.Optimizer, generator: torch.Generator) -> None:
        actor.load_state_dict(self.actor)
        optim.load_state_dict(self.optim)
        generator.set_state(self.generator)
