"""What every algorithm shares: the networks and optimisers, the per-agent actor step (PPO's, with an optional
intrinsic term), the critic step, and checkpointable state. An algorithm subclasses `Algorithm` and
implements `update`; the sequential ones (HAPPO and those built on it) subclass `Sequential`
(madpo/algos/sequential.py).

Register a new algorithm by decorating its class with `@register` in its own module under madpo/algos/
(found automatically) and adding madpo/conf/algo/<name>.yaml.
"""

from __future__ import annotations

import math
from collections import defaultdict
from types import SimpleNamespace
from typing import Any, ClassVar, NamedTuple

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch import Tensor, nn

from madpo import metrics as M
from madpo.data import Batch, EnvSpec
from madpo.nets import Critic, GaussianActor, ValueNorm, gaussian_log_prob


class Diverged(ArithmeticError):
    """Training cannot go on; the message is one line naming the quantity and why (the trainer adds the
    iteration)."""


class NonFiniteLoss(Diverged):
    """A loss became nan or inf; `quantity` names it (e.g. 'loss/policy of agent 2')."""

    def __init__(self, quantity: str, value: float, cause: str | None = None):
        self.quantity, self.value, self.cause = quantity, value, cause
        self.value_kind = "nan" if value != value else "inf"
        super().__init__(f"{quantity} is {self.value_kind}" + (f"; {cause}" if cause else ""))


REGISTRY: dict[str, type[Algorithm]] = {}


def register(cls: type[Algorithm]) -> type[Algorithm]:
    """Class decorator: make `cls` available as algo=<cls.name>."""
    REGISTRY[cls.name] = cls
    return cls


class Stats:
    """Collects scalar diagnostics over gradient steps and agents; `means()` averages each."""

    def __init__(self) -> None:
        self.values: dict[str, list[float]] = defaultdict(list)

    def add(self, items: dict[str, float]) -> None:
        for key, value in items.items():
            self.values[key].append(float(value))

    def add_for_agent(self, agent: int, items: dict[str, float]) -> None:
        """Add each value under its name (averaged over agents) and under its per-agent name."""
        self.add(items | {M.per_agent(key, agent): value for key, value in items.items()})

    def means(self) -> dict[str, float]:
        return {key: float(np.mean(vals)) for key, vals in self.values.items()}


def sample_kl(new_log_probs: Tensor, old_log_probs: Tensor) -> Tensor:
    """KL(rollout policy || current policy) from the batch's own actions: the k3 estimator, batch mean."""
    log_ratio = new_log_probs - old_log_probs
    return ((torch.exp(log_ratio) - 1.0) - log_ratio).mean()


def check_finite(value: Tensor, quantity: str) -> None:
    if not torch.isfinite(value).all():
        raise NonFiniteLoss(
            quantity, float(value.detach().reshape(-1)[~torch.isfinite(value.reshape(-1))][0])
        )


def adam(module: nn.Module, lr: float, eps: float) -> torch.optim.Adam:
    """Adam over `module`'s parameters in PyTorch's multi-tensor (foreach) form: each step is a few calls
    over all the parameter tensors instead of a few per tensor, which the many small tensors of these
    networks make a third faster on CPU (HARL's LayerNorms add two per layer), and it gives the
    per-tensor path's results bit for bit. (The fused kernel is faster again but rounds differently.)"""
    return torch.optim.Adam(module.parameters(), lr=lr, eps=eps, foreach=True)


def make_actor(cfg: DictConfig, spec: EnvSpec) -> GaussianActor:
    """One agent's actor as cfg.train describes it (drawing its initial weights from torch's global RNG)."""
    train = cfg.train
    return GaussianActor(
        spec.obs_dim,
        spec.act_dim,
        list(train.hidden),
        train.init_std,
        train.final_gain,
        train.layer_norm,
        train.std,
        train.std_x_coef,
        train.std_y_coef,
    )


def incentive_strength(
    actor: nn.Module, surrogate: Tensor, incentive: Tensor, incentive_grads: tuple[Tensor | None, ...]
) -> dict[str, float]:
    """How much an intrinsic term weighs against the surrogate (with its entropy bonus) in one actor loss.

    share: |incentive| / (|surrogate| + |incentive|), in [0, 1]. grad_ratio: the norm of the incentive's
    gradient over the surrogate's, both with respect to the actor's parameters (before clipping): above 1
    the incentive moves the policy more than the reward does; near 0 it does nothing. Called right after
    the backward pass of (surrogate - incentive), with `incentive_grads` (d incentive / d parameters, in
    `trainable(actor)` order) taken before it: the surrogate's gradient is then p.grad + incentive_grads.
    """
    surrogate_grads = tuple(
        None if p.grad is None else p.grad if g is None else p.grad + g
        for p, g in zip(trainable(actor), incentive_grads, strict=True)
    )
    norm_surrogate, norm_incentive = _global_norm(surrogate_grads), _global_norm(incentive_grads)
    value_s, value_i = abs(surrogate.item()), abs(incentive.item())
    share = value_i / (value_s + value_i) if value_s + value_i > 0 else 0.0
    ratio = norm_incentive / norm_surrogate if norm_surrogate > 0 else math.inf
    return {M.INCENTIVE_SHARE: share, M.INCENTIVE_GRAD_RATIO: ratio}


def gradients(actor: nn.Module, value: Tensor) -> tuple[Tensor | None, ...]:
    """d value / d parameters of the actor (`trainable` order), keeping the graph for a later backward."""
    if not value.requires_grad:  # a constant term (e.g. no divergence estimated yet): no gradient
        return (None,) * len(trainable(actor))
    return torch.autograd.grad(value, trainable(actor), retain_graph=True, allow_unused=True)


def trainable(actor: nn.Module) -> list[nn.Parameter]:
    """The parameters an optimiser steps, in registration order."""
    return [p for p in actor.parameters() if p.requires_grad]


def _global_norm(grads: tuple[Tensor | None, ...]) -> float:
    return math.sqrt(sum(float(g.square().sum()) for g in grads if g is not None))


class ExtraTerm:
    """An intrinsic term in one agent's objective for one iteration (MADPO's mutual divergence).

    The algorithm builds one per agent per iteration, holding what the term compares against; the actor
    update calls it at every gradient step and maximises it beside the surrogate.
    """

    def __init__(self, actor: GaussianActor):
        self.actor = actor

    def __call__(self, batch_mean: Tensor | None) -> Tensor:
        """The term at this gradient step. `batch_mean`: the actor's differentiable mean on the agent's whole
        batch from this step's forward pass (None on a minibatch), for terms that can use its rows."""
        raise NotImplementedError

    def gradients(self, value: Tensor) -> tuple[Tensor | None, ...]:
        """d value / d the actor's parameters, for `incentive_strength` (the graph is kept)."""
        return gradients(self.actor, value)


class ActorStep(NamedTuple):
    """What one agent's policy step leaves: its diagnostics, and the log-probabilities of the batch's actions
    under the updated policy (no gradient; the sequential scheme folds them into the next agent's factor,
    so the step's closing forward pass is not run twice)."""

    stats: dict[str, float]
    log_probs: Tensor


class Algorithm:
    """Base of every on-policy CTDE algorithm: per-agent Gaussian actors, one V critic on the global state."""

    name: ClassVar[str]
    shares_actor: ClassVar[bool] = False  # MAPPO: one actor for all agents

    def __init__(self, cfg: DictConfig, spec: EnvSpec, seed: int):
        train = cfg.train
        self.cfg, self.spec = cfg, spec
        # cfg.train as plain attributes: OmegaConf lookups in the per-step loops cost ~10% of an update
        self.train_cfg = SimpleNamespace(**OmegaConf.to_container(cfg.train, resolve=True))
        self.rng = np.random.default_rng(seed)  # agent orders, sample subsets
        self.generator = torch.Generator().manual_seed(
            seed
        )  # minibatch permutations, reparameterisation noise
        n_actors = 1 if self.shares_actor else spec.n_agents
        unique = [make_actor(cfg, spec) for _ in range(n_actors)]
        optims = [adam(a, train.actor_lr, train.opti_eps) for a in unique]
        self.actors: list[GaussianActor] = unique * spec.n_agents if self.shares_actor else unique
        self.actor_optims: list[torch.optim.Adam] = optims * spec.n_agents if self.shares_actor else optims
        self.critic = Critic(spec.state_dim, list(train.hidden), train.layer_norm)
        self.critic_optim = adam(self.critic, train.critic_lr, train.opti_eps)
        self.value_norm = ValueNorm(enabled=bool(train.value_norm))

    # ---- the algorithm's own part ---------------------------------------------------------------
    def update(self, batch: Batch) -> dict[str, float]:
        """Improve the actors and the critic on one iteration's batch; return diagnostics (metric names)."""
        raise NotImplementedError

    # ---- shared pieces ----------------------------------------------------------------------------
    def agent_order(self) -> list[int]:
        """The order of this iteration's sequential update (cfg.algo.order)."""
        order = self.cfg.algo.get("order", "random")
        if order == "default":
            return list(self.spec.default_order)
        if order == "specialization":
            return list(self.spec.specialization_order)
        return [int(i) for i in self.rng.permutation(self.spec.n_agents)]

    @staticmethod
    def normalized_advantages(batch: Batch) -> Tensor:
        adv = batch.advantages
        return (adv - adv.mean()) / (adv.std() + 1e-5)

    def minibatches(self, n: int, count: int) -> list[Tensor | slice]:
        if count == 1:
            return [slice(None)]
        return list(torch.randperm(n, generator=self.generator).chunk(count))

    def update_actor(
        self,
        agent: int,
        obs: Tensor,
        actions: Tensor,
        old_log_probs: Tensor,
        weights: Tensor,
        ratio_scale: Tensor | None = None,
        clip: float | None = None,
        extra: ExtraTerm | None = None,
    ) -> ActorStep:
        """One agent's policy step; here PPO epochs maximising E[min(r w, clip(r) w)] + entropy bonus + extra.

        `weights` is the advantage, times HAPPO's factor M for sequential algorithms (Eq. 1-2).
        `ratio_scale` (fixed, per sample) multiplies r inside the clip (A2PO: the preceding agents' clipped
        joint ratio); `clip` replaces train.clip (A2PO's per-position clipping parameter); `extra` is an
        intrinsic term maximised beside the surrogate at every gradient step (MADPO's divergence).
        """
        train, actor, optim = self.train_cfg, self.actors[agent], self.actor_optims[agent]
        clip = train.clip if clip is None else clip
        entropy_coef = self.cfg.algo.get("entropy_coef", 0.0)
        stats = Stats()
        first_step = True
        inputs = actor.prepared(obs)  # once: the observations do not change within the update
        for _ in range(train.ppo_epochs):
            for mb in self.minibatches(obs.shape[0], train.num_minibatches):
                mean = actor.mean_of_prepared(inputs[mb])
                log_probs = gaussian_log_prob(actions[mb], mean, actor.log_std)
                ratio = torch.exp(log_probs - old_log_probs[mb])
                if ratio_scale is not None:
                    ratio = ratio * ratio_scale[mb]
                w = weights[mb]
                policy_loss = -torch.min(ratio * w, ratio.clamp(1.0 - clip, 1.0 + clip) * w).mean()
                entropy = actor.entropy()
                loss = policy_loss - entropy_coef * entropy
                term = None
                if extra is not None:  # the whole batch's means are offered to the term (minibatch: none)
                    term = extra(mean if isinstance(mb, slice) else None)
                measure = term is not None and first_step  # the term's weight, once per agent
                if measure:  # the term's own graph is small: its backward, not the surrogate's
                    surrogate, term_grads = loss, extra.gradients(term)
                if term is not None:
                    loss = loss - term
                check_finite(loss, f"{M.LOSS_POLICY} of agent {agent}")
                optim.zero_grad(set_to_none=True)
                loss.backward()
                if measure:
                    stats.add_for_agent(agent, incentive_strength(actor, surrogate, term, term_grads))
                grad_norm = nn.utils.clip_grad_norm_(actor.parameters(), train.max_grad_norm)
                check_finite(grad_norm, f"{M.GRAD_NORM_ACTOR} of agent {agent}")
                optim.step()
                first_step = False
                stats.add(
                    {
                        M.LOSS_POLICY: policy_loss.item(),
                        M.ENTROPY: entropy.item(),
                        M.GRAD_NORM_ACTOR: grad_norm.item(),
                        M.CLIP_FRACTION: ((ratio - 1.0).abs() > clip).float().mean().item(),
                    }
                )
        with torch.no_grad():
            new_log_probs = actor.log_prob_of_prepared(inputs, actions)
            stats.add({M.KL_OLD: sample_kl(new_log_probs, old_log_probs).item()})
        return ActorStep(stats.means(), new_log_probs)

    def update_critic(self, batch: Batch) -> dict[str, float]:
        """Clipped Huber value loss on normalised returns (HARL), after updating the normaliser once."""
        train = self.train_cfg
        self.value_norm.update(batch.returns)
        targets = self.value_norm.normalize(batch.returns)
        stats = Stats()
        for _ in range(train.critic_epochs):
            for mb in self.minibatches(targets.shape[0], train.critic_num_minibatches):
                values, old = self.critic(batch.state[mb]), batch.value_preds[mb]
                clipped = old + (values - old).clamp(-train.clip, train.clip)
                loss = torch.max(
                    nn.functional.huber_loss(values, targets[mb], reduction="none", delta=train.huber_delta),
                    nn.functional.huber_loss(clipped, targets[mb], reduction="none", delta=train.huber_delta),
                ).mean()
                check_finite(loss, M.LOSS_VALUE)
                self.critic_optim.zero_grad(set_to_none=True)
                loss.backward()
                grad_norm = nn.utils.clip_grad_norm_(self.critic.parameters(), train.max_grad_norm)
                check_finite(grad_norm, M.GRAD_NORM_CRITIC)
                self.critic_optim.step()
                stats.add({M.LOSS_VALUE: loss.item(), M.GRAD_NORM_CRITIC: grad_norm.item()})
        return stats.means()

    def learning_rates(self) -> dict[str, float]:
        return {
            M.LR_ACTOR: self.actor_optims[0].param_groups[0]["lr"],
            M.LR_CRITIC: self.critic_optim.param_groups[0]["lr"],
        }

    # ---- checkpointing ----------------------------------------------------------------------------
    def _unique_actors(self) -> list[GaussianActor]:
        return self.actors[:1] if self.shares_actor else self.actors

    def _unique_optims(self) -> list[torch.optim.Adam]:
        return self.actor_optims[:1] if self.shares_actor else self.actor_optims

    def state_dict(self) -> dict[str, Any]:
        """Everything `update` depends on: models, optimisers, normaliser, generators, extra state."""
        return {
            "actors": [a.state_dict() for a in self._unique_actors()],
            "actor_optims": [o.state_dict() for o in self._unique_optims()],
            "critic": self.critic.state_dict(),
            "critic_optim": self.critic_optim.state_dict(),
            "value_norm": self.value_norm.state_dict(),
            "rng": self.rng.bit_generator.state,
            "generator": self.generator.get_state(),
            "extra": self.extra_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for actor, s in zip(self._unique_actors(), state["actors"], strict=True):
            actor.load_state_dict(s)
        for optim, s in zip(self._unique_optims(), state["actor_optims"], strict=True):
            optim.load_state_dict(s)
        self.critic.load_state_dict(state["critic"])
        self.critic_optim.load_state_dict(state["critic_optim"])
        self.value_norm.load_state_dict(state["value_norm"])
        self.rng.bit_generator.state = state["rng"]
        self.generator.set_state(state["generator"])
        self.load_extra_state(state["extra"])

    def extra_state(self) -> Any:
        """Algorithm-specific state kept across iterations (MADPO: the previous iteration's samples)."""
        return None

    def load_extra_state(self, state: Any) -> None:
        pass
