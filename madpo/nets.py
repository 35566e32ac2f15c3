"""Networks shared by every algorithm: Gaussian actors, the centralised V critic, and value normalisation.

Initialisation and shapes follow HARL (the official HAPPO code): ReLU MLPs, orthogonal weights with gain
sqrt(2) on hidden layers and a small gain on the actor's mean layer, zero biases, a state-independent
log-std per action dimension. With `layer_norm` the MLPs are HARL's default network
(`use_feature_normalization: True` in harl/models/base/mlp.py): a LayerNorm over the input features, and
every hidden layer Linear -> ReLU -> LayerNorm (LayerNorm weight 1, bias 0). HARL's MaMuJoCo wrapper also
standardises each observation over its own entries, which the input LayerNorm already does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn

from madpo.divergence import gaussian_entropy
from madpo.options import STD_MODES

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def mlp(
    in_dim: int, hidden: Sequence[int], out_dim: int, final_gain: float, layer_norm: bool = False
) -> nn.Sequential:
    """ReLU MLP with orthogonal init (gain sqrt(2) on hidden layers, `final_gain` on the output layer).

    `layer_norm`: a LayerNorm over the input, and one after each hidden layer's ReLU (HARL's network).
    LayerNorms draw no random numbers, so the Linear layers get the same weights either way. With
    env.obs_mode=local, agents' observations are zero-padded to the largest agent's size and the input
    LayerNorm's statistics include those zeros (the same in rollouts and updates); with global observations
    every agent's input has the same size, so nothing is padded.
    """
    layers: list[nn.Module] = [nn.LayerNorm(in_dim)] if layer_norm else []
    sizes = [in_dim, *hidden]
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [_orthogonal(nn.Linear(a, b), math.sqrt(2.0)), nn.ReLU()]
        if layer_norm:
            layers.append(nn.LayerNorm(b))
    layers.append(_orthogonal(nn.Linear(sizes[-1], out_dim), final_gain))
    return nn.Sequential(*layers)


def _orthogonal(layer: nn.Linear, gain: float) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain=gain)
    nn.init.zeros_(layer.bias)
    return layer


class GaussianActor(nn.Module):
    """pi(a|o) = N(mean(o), diag(std)^2) with a state-independent std, parameterised by `std_param`.

    std_mode "exp": std = exp(std_param), starting at `init_std`, unbounded. "sigmoid" (HARL's DiagGaussian):
    std = std_y_coef * sigmoid(std_param / std_x_coef) with std_param starting at std_x_coef, so the std
    starts at std_y_coef * sigmoid(1) (0.366 for HARL's 1 and 0.5) and never exceeds std_y_coef.
    `log_std` is the log of that std in either mode (with a gradient), which every user reads.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: Sequence[int],
        init_std: float,
        final_gain: float,
        layer_norm: bool = False,
        std_mode: str = "exp",
        std_x_coef: float = 1.0,
        std_y_coef: float = 0.5,
    ):
        super().__init__()
        if std_mode not in STD_MODES:
            raise ValueError(f"std_mode must be one of {', '.join(STD_MODES)}, got {std_mode!r}")
        self.mean_net = mlp(obs_dim, hidden, act_dim, final_gain, layer_norm)
        self.std_mode, self.std_x_coef, self.log_std_y = std_mode, float(std_x_coef), math.log(std_y_coef)
        start = math.log(init_std) if std_mode == "exp" else float(std_x_coef)
        self.std_param = nn.Parameter(torch.full((act_dim,), start))

    @property
    def log_std(self) -> Tensor:
        """log std per action dimension, [act_dim]."""
        if self.std_mode == "exp":
            return self.std_param
        return nn.functional.logsigmoid(self.std_param / self.std_x_coef) + self.log_std_y

    def forward(self, obs: Tensor | NormalisedObs) -> Tensor:
        """The action mean; from `normalised(obs)` the same values bit for bit, with a cheaper backward."""
        if isinstance(obs, NormalisedObs):
            return self._mean_of_normalised(obs.rows)
        return self.mean_net(obs)

    def normalised(self, obs: Tensor) -> Tensor | NormalisedObs:
        """obs with each row normalised once (no gradient) when the network starts with a LayerNorm (HARL's
        feature normalisation), else obs itself. An update normalises its batch once for all its epochs:
        the observations do not change within it, and `forward` then skips that step."""
        first = self.mean_net[0]
        if not isinstance(first, nn.LayerNorm):
            return obs
        with torch.no_grad():
            return NormalisedObs(nn.functional.layer_norm(obs, first.normalized_shape, eps=first.eps))

    def _mean_of_normalised(self, rows: Tensor) -> Tensor:
        """Through the modules, the input LayerNorm's weights make autograd carry the gradient back through
        the first Linear layer (one [batch, out] x [out, in] product per step) and through the LayerNorm
        kernel; `_NormalisedInputLayer` takes all four parameters' gradients from one product instead."""
        norm, linear, *rest = self.mean_net  # mlp(): the input LayerNorm is followed by a Linear layer
        h = _NormalisedInputLayer.apply(rows, norm.weight, norm.bias, linear.weight, linear.bias)
        for module in rest:
            h = module(h)
        return h

    def log_prob(self, obs: Tensor | NormalisedObs, actions: Tensor) -> Tensor:
        """Joint log-density of `actions` (summed over action dimensions), shape [batch]."""
        return gaussian_log_prob(actions, self(obs), self.log_std)

    def log_prob_per_dim(self, obs: Tensor, actions: Tensor) -> Tensor:
        """Log-density of each action dimension, shape [batch, act_dim]."""
        return gaussian_log_prob_per_dim(actions, self.mean_net(obs), self.log_std)

    def entropy(self) -> Tensor:
        """Entropy of the policy (the same at every state, since the std does not depend on it)."""
        return gaussian_entropy(self.log_std)

    def linear_layers(self) -> list[nn.Linear]:
        return [m for m in self.mean_net if isinstance(m, nn.Linear)]


class NormalisedObs:
    """Observations already normalised by an actor's input LayerNorm (`GaussianActor.normalised`)."""

    __slots__ = ("rows",)

    def __init__(self, rows: Tensor):
        self.rows = rows

    def __getitem__(self, index: Tensor | slice) -> NormalisedObs:
        return NormalisedObs(self.rows[index])

    @property
    def shape(self) -> torch.Size:
        return self.rows.shape


class _NormalisedInputLayer(torch.autograd.Function):
    """z = (xhat * gamma + beta) W^T + b: the input LayerNorm's affine part and the first Linear layer, on
    inputs xhat normalised beforehand (they need no gradient).

    The forward pass is the modules' bit for bit (the affine part as one addcmul rounds as nn.LayerNorm's
    kernel does). The backward pass takes every gradient from one product G = dz^T xhat: dW = G * gamma +
    (sum_n dz_n)^T beta, d gamma_c = sum_k W_kc G_kc, d beta = (sum_n dz_n) W, db = sum_n dz_n, where
    autograd through the modules makes two products of that size (dW, and dz W for the LayerNorm's
    weights) and runs the LayerNorm's backward kernel.
    """

    @staticmethod
    def forward(ctx, xhat: Tensor, gamma: Tensor, beta: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
        ctx.save_for_backward(xhat, gamma, beta, weight)
        return torch.addmm(bias, torch.addcmul(beta, xhat, gamma), weight.t())

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: Tensor) -> tuple[Tensor | None, ...]:
        xhat, gamma, beta, weight = ctx.saved_tensors
        products = grad.t().mm(xhat)  # [out, in]
        grad_bias = grad.sum(0)
        grad_weight = (products * gamma).addr_(grad_bias, beta)
        grad_gamma = (products * weight).sum(0)
        grad_beta = grad_bias @ weight
        return None, grad_gamma, grad_beta, grad_weight, grad_bias


def gaussian_log_prob(actions: Tensor, mean: Tensor, log_std: Tensor) -> Tensor:
    """Joint log-density of diagonal-Gaussian actions, summed over the last (action) dimension."""
    return gaussian_log_prob_per_dim(actions, mean, log_std).sum(-1)


def gaussian_log_prob_per_dim(actions: Tensor, mean: Tensor, log_std: Tensor) -> Tensor:
    z = (actions - mean) * torch.exp(-log_std)
    return -0.5 * z * z - log_std - LOG_SQRT_2PI


class StackedActors:
    """A frozen snapshot of every agent's actor as batched weights: one bmm per layer for all agents.

    Rollouts call the actors once per environment step; stacking the agents turns n_agents small matmuls
    into one. Agents sharing an actor (MAPPO) simply repeat its weights. LayerNorms are stacked the same
    way: one normalisation over every agent's features, then each agent's own weight and bias.
    """

    def __init__(self, actors: Sequence[GaussianActor]):
        structure = [_layer_kind(m) for m in actors[0].mean_net]
        if any([_layer_kind(m) for m in a.mean_net] != structure for a in actors):
            raise ValueError("StackedActors: every actor must have the same layers")
        # (kind, weight, bias, eps) per layer; weights [n_agents, in, out] (Linear) or [n_agents, 1, d]
        self.layers: list[tuple[str, Tensor | None, Tensor | None, float]] = []
        with torch.no_grad():
            for k, kind in enumerate(structure):
                modules = [a.mean_net[k] for a in actors]
                if kind == _LINEAR:
                    weight = torch.stack([m.weight.t() for m in modules]).contiguous()
                    self.layers.append(
                        (kind, weight, torch.stack([m.bias for m in modules]).unsqueeze(1), 0.0)
                    )
                elif kind == _NORM:
                    weight = torch.stack([m.weight for m in modules]).unsqueeze(1)
                    bias = torch.stack([m.bias for m in modules]).unsqueeze(1)
                    self.layers.append((kind, weight, bias, float(modules[0].eps)))
                else:
                    self.layers.append((kind, None, None, 0.0))
            self.log_std = torch.stack([a.log_std.detach() for a in actors]).unsqueeze(1).clone()
        self.std = torch.exp(self.log_std)

    def mean(self, obs: Tensor) -> Tensor:
        """obs [n_agents, n, obs_dim] -> action means [n_agents, n, act_dim]."""
        h = obs
        for kind, weight, bias, eps in self.layers:
            if kind == _LINEAR:
                h = torch.baddbmm(bias, h, weight)
            elif kind == _RELU:
                h = torch.relu(h)
            else:
                # the affine part as one addcmul: it rounded as nn.LayerNorm's fused kernel in our checks
                h = torch.addcmul(bias, nn.functional.layer_norm(h, h.shape[-1:], eps=eps), weight)
        return h


class MeanTangents:
    """Jacobian-vector products of an actor's action mean at fixed parameters: v -> J v, J = d mean / d theta.

    HATRPO's Fisher-vector products need J v ten times per agent and iteration. Autograd's options are slow
    here: a backward pass through the KL gradient's graph (double backward through LayerNorm costs several
    gradients), or torch.func.jvp (forward-mode LayerNorm). The MLP is only Linear, ReLU and LayerNorm, so
    the forward pass is traced once (each layer's input, ReLU mask, normalised features) and every product
    is then pushed through the cached trace: two matmuls per Linear layer and a few elementwise passes per
    LayerNorm. tests/test_hatrpo.py checks it against torch.func.jvp.
    """

    def __init__(self, mean_net: nn.Sequential, obs: Tensor):
        # per layer: (kind, module, cached primal tensors); the primal pass runs once, without a graph
        self.steps: list[tuple[str, nn.Module, tuple[Tensor, ...]]] = []
        x = obs
        with torch.no_grad():
            for module in mean_net:
                kind = _layer_kind(module)
                if kind == _LINEAR:
                    self.steps.append((kind, module, (x,)))
                    x = torch.addmm(module.bias, x, module.weight.t())
                elif kind == _RELU:
                    mask = (x > 0).to(x.dtype)
                    self.steps.append((kind, module, (mask,)))
                    x = x * mask
                else:
                    centred = x - x.mean(-1, keepdim=True)
                    rstd = torch.rsqrt(centred.square().mean(-1, keepdim=True) + module.eps)
                    normalised = centred * rstd
                    self.steps.append((kind, module, (normalised, rstd)))
                    x = torch.addcmul(module.bias, normalised, module.weight)
        self.params = [p for _, module, _ in self.steps for p in module.parameters()]

    def __call__(self, tangents: Sequence[Tensor]) -> Tensor:
        """J v for `tangents`, one per parameter in `self.params` order (mean_net.parameters()'s)."""
        of = dict(zip((id(p) for p in self.params), tangents, strict=True))
        dx: Tensor | None = None  # the input (observations) has no tangent
        with torch.no_grad():
            for kind, module, cached in self.steps:
                if kind == _LINEAR:
                    d = torch.addmm(of[id(module.bias)], cached[0], of[id(module.weight)].t())
                    dx = d if dx is None else d.addmm_(dx, module.weight.t())
                elif kind == _RELU:
                    dx = None if dx is None else dx * cached[0]
                else:
                    normalised, rstd = cached
                    d = torch.addcmul(of[id(module.bias)], normalised, of[id(module.weight)])
                    if dx is not None:
                        # d normalised = rstd (dx - mean(dx) - normalised mean(normalised dx))
                        t = dx - dx.mean(-1, keepdim=True)
                        t.addcmul_(normalised, (normalised * dx).mean(-1, keepdim=True), value=-1.0)
                        d.addcmul_(t.mul_(rstd), module.weight)
                    dx = d
        assert dx is not None  # an MLP ends with a Linear layer
        return dx


_LINEAR, _RELU, _NORM = "linear", "relu", "norm"


def _layer_kind(module: nn.Module) -> str:
    if isinstance(module, nn.Linear):
        return _LINEAR
    if isinstance(module, nn.ReLU):
        return _RELU
    if isinstance(module, nn.LayerNorm):
        return _NORM
    raise TypeError(
        f"{type(module).__name__} has no hand-written batched or tangent form "
        "(the MLPs are Linear, ReLU and LayerNorm)"
    )


class Critic(nn.Module):
    """Centralised V(s) on the global state (outputs are in normalised units when value norm is on)."""

    def __init__(self, state_dim: int, hidden: Sequence[int], layer_norm: bool = False):
        super().__init__()
        self.net = mlp(state_dim, hidden, 1, final_gain=1.0, layer_norm=layer_norm)

    def forward(self, state: Tensor) -> Tensor:
        return self.net(state).squeeze(-1)


class ValueNorm(nn.Module):
    """Running mean/std of value targets (a debiased exponential average, as HARL's ValueNorm).

    The critic learns normalised targets; its outputs are denormalised before GAE. With `enabled=False`
    it is the identity.
    """

    def __init__(self, enabled: bool = True, beta: float = 0.99999, epsilon: float = 1e-5):
        super().__init__()
        self.enabled = enabled
        self.beta = beta
        self.epsilon = epsilon
        self.register_buffer("running_mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("running_mean_sq", torch.zeros((), dtype=torch.float64))
        self.register_buffer("debiasing_term", torch.zeros((), dtype=torch.float64))

    def update(self, targets: Tensor) -> None:
        if not self.enabled:
            return
        x = targets.detach().to(torch.float64)
        self.running_mean.mul_(self.beta).add_(x.mean() * (1.0 - self.beta))
        self.running_mean_sq.mul_(self.beta).add_((x * x).mean() * (1.0 - self.beta))
        self.debiasing_term.mul_(self.beta).add_(1.0 - self.beta)

    def _mean_std(self) -> tuple[Tensor, Tensor]:
        debias = self.debiasing_term.clamp(min=self.epsilon)
        mean = self.running_mean / debias
        var = (self.running_mean_sq / debias - mean * mean).clamp(min=1e-2)
        return mean.float(), var.sqrt().float()

    def normalize(self, x: Tensor) -> Tensor:
        if not self.enabled:
            return x
        mean, std = self._mean_std()
        return (x - mean) / std

    def denormalize(self, x: Tensor) -> Tensor:
        if not self.enabled:
            return x
        mean, std = self._mean_std()
        return x * std + mean


def non_finite_actions(
    actors: Sequence[GaussianActor], obs: Tensor, mean: Tensor, std: Tensor, lr: str
) -> str:
    """Which agent's actions are nan or inf, and the likely cause, in one line (before the env sees them)."""
    bad = ~torch.isfinite(mean + std)
    agent = int(bad.flatten(1).any(1).nonzero()[0])
    what = f"the actions of agent {agent} are not finite"
    if not torch.isfinite(obs[agent]).all():
        return f"{what}: its observation is (the environment's state is not finite)"
    params = [p.detach() for p in actors[agent].parameters()]
    if not all(torch.isfinite(p).all() for p in params):
        return (
            f"{what}: its network's parameters are nan or inf, so the last update diverged ({lr}; lower it)"
        )
    if not torch.isfinite(std[agent]).all():
        log_std = float(actors[agent].log_std.detach().max())
        return f"{what}: its std is inf, the last update grew its log std to {log_std:.3g} ({lr}; lower it)"
    largest = max(float(p.abs().max()) for p in params)
    return (
        f"{what}: its mean overflowed; the last update grew its parameters to |w| up to {largest:.3g} "
        f"({lr}; lower it)"
    )
