"""What every algorithm shares: the networks and optimisers, the per-agent actor step (PPO's, with an optional
intrinsic term), the critic step, and checkpointable state. An algorithm subclasses `Algorithm` and
implements `update`; the sequential ones (HAPPO and those built on it) subclass `Sequential`
(madpo/algos/sequential.py).

Register a new algorithm by decorating its class with `@register` in its own module under madpo/algos/
(found automatically) and adding madpo/conf/algo/<name>.yaml.
"""

from __future__ import annotations

from collections import defaultdict
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch import Tensor, nn

from madpo import metrics as M
from madpo.data import Batch, EnvSpec
from madpo.nets import Critic, GaussianActor, ValueNorm, gaussian_log_prob

if TYPE_CHECKING:
    from madpo.algos.monitor import MonitoredIncentive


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


def gradients(actor: nn.Module, value: Tensor) -> tuple[Tensor | None, ...]:
    """d value / d parameters of the actor (`trainable` order), keeping the graph for a later backward."""
    if not value.requires_grad:  # a constant term (e.g. no divergence estimated yet): no gradient
        return (None,) * len(trainable(actor))
    return torch.autograd.grad(value, trainable(actor), retain_graph=True, allow_unused=True)


def trainable(actor: nn.Module) -> list[nn.Parameter]:
    """The parameters an optimiser steps, in registration order."""
    return [p for p in actor.parameters() if p.requires_grad]


class Incentive:
    """An intrinsic term in one agent's objective for one iteration (MADPO's mutual divergence).

    The algorithm builds one per agent per iteration, holding what the term compares against; the actor
    step maximises it beside the surrogate at every gradient step, through the incentive monitor
    (madpo/algos/monitor.py), which reads what a call leaves in `estimates` and `diagnostics`.
    """

    bound: float | None = None  # the largest estimate its samples can give, when known (runaway check)

    def bound_reason(self) -> str:
        """Completes 'Nx the <bound> that ...' in the runaway diagnosis: where the bound comes from."""
        return "its samples can give"

    def __init__(self, actor: GaussianActor):
        self.actor = actor
        self.estimates: dict[str, float] = {}  # the last call's estimates by metric name
        self.diagnostics: dict[str, float] = {}  # and anything else it logs, by metric name
        self.rows: Tensor | None = None  # batch rows of the means, when taken from the step's forward
        self.rows_obs: Tensor | None = None  # the observations of those rows

    def __call__(self, batch_mean: Tensor | None) -> Tensor:
        """The term at this gradient step. `batch_mean`: the actor's differentiable mean on the agent's whole
        batch from this step's forward pass (None on a minibatch), for terms that can use its rows."""
        raise NotImplementedError

    def means(self, obs: Tensor, batch_mean: Tensor | None, subset: Tensor) -> Tensor:
        """The actor's means at obs = the batch rows `subset`: rows of the step's batch forward when there
        is one (no second forward pass and backward), else a forward pass on obs."""
        if batch_mean is None:
            self.rows = None
            return self.actor(obs)
        self.rows, self.rows_obs = batch_mean[subset], obs
        return self.rows

    def gradients(self, value: Tensor) -> tuple[Tensor | None, ...]:
        """d value / d the actor's parameters, for the monitor's gradient ratio (the graph is kept).

        When the means are rows of the batch forward, the term's graph runs through all the batch: take
        the gradient at the rows, then carry it through a forward of the mean network on those rows alone
        (the same Jacobian: every layer acts row by row), which leaves the training step's backward as it is.
        """
        if self.rows is None or not value.requires_grad:
            return gradients(self.actor, value)
        params, net_params = trainable(self.actor), trainable(self.actor.mean_net)
        net_ids = {id(p) for p in net_params}
        others = [p for p in params if id(p) not in net_ids]  # the std parameter
        d_rows, *d_others = torch.autograd.grad(
            value, [self.rows, *others], retain_graph=True, allow_unused=True
        )
        d_net: tuple[Tensor | None, ...] = (None,) * len(net_params)
        if d_rows is not None:
            rows = self.actor.mean_net(self.rows_obs)
            d_net = torch.autograd.grad(rows, net_params, grad_outputs=d_rows, allow_unused=True)
        found = dict(zip(map(id, net_params), d_net, strict=True))
        found |= dict(zip(map(id, others), d_others, strict=True))
        return tuple(found[id(p)] for p in params)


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
        self.updates = 0  # update calls so far (checkpointed): the monitor's iteration count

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
        incentive: MonitoredIncentive | None = None,
    ) -> ActorStep:
        """One agent's policy step; here PPO epochs maximising E[min(r w, clip(r) w)] + entropy + incentive.

        `weights` is the advantage, times HAPPO's factor M for sequential algorithms (Eq. 1-2).
        `ratio_scale` (fixed, per sample) multiplies r inside the clip (A2PO: the preceding agents' clipped
        joint ratio); `clip` replaces train.clip (A2PO's per-position clipping parameter); `incentive` is an
        intrinsic term maximised beside the surrogate at every gradient step (MADPO's divergence), as the
        incentive monitor hands it over (madpo/algos/monitor.py).
        """
        train, actor, optim = self.train_cfg, self.actors[agent], self.actor_optims[agent]
        clip = train.clip if clip is None else clip
        entropy_coef = self.cfg.algo.get("entropy_coef", 0.0)
        stats = Stats()
        obs = actor.normalised(obs)  # once: the observations do not change within the update
        for _ in range(train.ppo_epochs):
            for mb in self.minibatches(obs.shape[0], train.num_minibatches):
                mean = actor(obs[mb])
                log_probs = gaussian_log_prob(actions[mb], mean, actor.log_std)
                ratio = torch.exp(log_probs - old_log_probs[mb])
                if ratio_scale is not None:
                    ratio = ratio * ratio_scale[mb]
                w = weights[mb]
                policy_loss = -torch.min(ratio * w, ratio.clamp(1.0 - clip, 1.0 + clip) * w).mean()
                entropy = actor.entropy()
                loss = policy_loss - entropy_coef * entropy
                if incentive is not None:  # the whole batch's means are offered to the term (minibatch: none)
                    loss = loss - incentive(loss, mean if isinstance(mb, slice) else None)
                check_finite(loss, f"{M.LOSS_POLICY} of agent {agent}")
                optim.zero_grad(set_to_none=True)
                loss.backward()
                if incentive is not None:
                    incentive.measure()
                grad_norm = nn.utils.clip_grad_norm_(actor.parameters(), train.max_grad_norm)
                check_finite(grad_norm, f"{M.GRAD_NORM_ACTOR} of agent {agent}")
                optim.step()
                stats.add(
                    {
                        M.LOSS_POLICY: policy_loss.item(),
                        M.ENTROPY: entropy.item(),
                        M.GRAD_NORM_ACTOR: grad_norm.item(),
                        M.CLIP_FRACTION: ((ratio - 1.0).abs() > clip).float().mean().item(),
                    }
                )
        if incentive is not None:
            incentive.finish()
        with torch.no_grad():
            new_log_probs = actor.log_prob(obs, actions)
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
            "updates": self.updates,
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
        self.updates = int(state.get("updates", 0))

    def extra_state(self) -> Any:
        """Algorithm-specific state kept across iterations (MADPO: the previous iteration's samples)."""
        return None

    def load_extra_state(self, state: Any) -> None:
        pass
