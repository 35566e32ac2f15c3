"""HATRPO (Kuba et al., 2022, "Trust Region Policy Optimisation in Multi-Agent Reinforcement Learning").

HAPPO's sequential scheme (madpo/algos/happo.py: order, the joint factor M of Eq. 2 folded in after each
agent, the critic trained once after all actors) with each agent's PPO epochs replaced by one trust-region
step, as HARL's hatrpo does:

    maximise  L(theta) = E[r_theta(a^i | o^i) M A]   subject to   E[KL(pi_old^i || pi_theta^i)] <= delta

- g = grad L at theta_old; x = F^-1 g by `cg_iters` conjugate-gradient steps on the Fisher-vector product
  (F + cg_damping I) v, F the Hessian of the batch-mean KL of the diagonal Gaussians at theta_old. HARL
  takes it as grad (grad KL . v), a backward pass through the KL gradient's graph; here it is the same
  matrix in its Gauss-Newton form J^T H J v (`fisher_vector_product`), about 3x cheaper with LayerNorms.
- Full step beta x, beta = sqrt(2 delta / x^T F x): the step reaching KL = delta on the quadratic model.
- Backtracking line search over `line_search_steps` fractions 1, b, b^2, ... (b = backtrack_coef): the first
  that keeps the measured KL < delta, improves L, and achieves more than `line_search_accept_ratio` of the
  linearly expected improvement is kept; if none does, the actor keeps its old parameters.

No entropy bonus (HARL's hatrpo has none); the whole batch is one step (no minibatches, no epochs).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import torch
from torch import Tensor
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from madpo import metrics as M
from madpo.algos.base import ActorStep, check_finite, register, sample_kl
from madpo.algos.happo import HAPPO
from madpo.divergence import gaussian_kl
from madpo.nets import GaussianActor, MeanTangents, gaussian_log_prob

if TYPE_CHECKING:
    from madpo.algos.monitor import MonitoredIncentive

# HATRPO's own diagnostics (means over agents): the trust region's measured KL and how often a step is kept.
TRUST_KL = "trust/kl"  # closed-form KL(pi_old || pi_new) after the accepted step (0 when rejected)
TRUST_ACCEPTED = "trust/accepted"  # share of agents whose line search accepted a step


def conjugate_gradient(
    matvec: Callable[[Tensor], Tensor], b: Tensor, iters: int, tol: float = 1e-10
) -> Tensor:
    """Approximately solve A x = b for symmetric positive-definite A given only x -> A x, from x = 0."""
    x = torch.zeros_like(b)
    residual = b.clone()
    direction = b.clone()
    rr = residual @ residual
    for _ in range(iters):
        if rr <= tol:
            break
        a_dir = matvec(direction)
        alpha = rr / (direction @ a_dir)
        x = x + alpha * direction
        residual = residual - alpha * a_dir
        rr_next = residual @ residual
        direction = residual + (rr_next / rr) * direction
        rr = rr_next
    return x


def fisher_vector_product(
    actor: GaussianActor, obs: Tensor, mean: Tensor, damping: float
) -> Callable[[Tensor], Tensor]:
    """v -> (F + damping I) v over [*actor.mean_net.parameters(), actor.std_param], at the current parameters.

    `mean` is the actor's mean on obs with its graph (actor(obs) or from normalised obs), which every
    product's backward pass reuses (retain_graph).

    F is the Hessian of mean_n KL(pi_old(.|o_n) || pi_theta(.|o_n)) at theta = theta_old. There the KL's
    gradient in the policy's outputs is zero, so F = J^T H J exactly: J the Jacobian of the outputs (the
    action mean of every sample, the log std), H the KL's Hessian in them, diagonal: 1 / (N var_d) for each
    mean entry, 2 for each log std. A product is one tangent pass (MeanTangents) and one backward pass of
    the mean, instead of a backward pass through the KL gradient's graph.
    """
    net = actor.mean_net
    tangents = MeanTangents(net, obs)
    net_params = tangents.params
    sizes = [p.numel() for p in net_params]
    n_net = sum(sizes)
    log_std = actor.log_std
    # each log std depends on its own parameter only, so d log_std / d std_param is this diagonal
    (log_std_slope,) = torch.autograd.grad(log_std.sum(), actor.std_param)
    mean_weight = torch.exp(-2.0 * log_std.detach()) / mean.shape[0]
    std_weight = 2.0 * log_std_slope.square()

    def product(v: Tensor) -> Tensor:
        jv = tangents([part.view_as(p) for part, p in zip(v[:n_net].split(sizes), net_params, strict=True)])
        jt_hjv = torch.autograd.grad(mean, net_params, jv * mean_weight, retain_graph=True)
        return torch.cat([*(g.reshape(-1) for g in jt_hjv), std_weight * v[n_net:]]) + damping * v

    return product


@register
class HATRPO(HAPPO):
    name = "hatrpo"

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
        """HAPPO's per-agent step, here one KL-constrained trust-region step on `weights` = M x advantage.

        HAPPO passes no ratio scale, clip or incentive; a trust region has no use for them.
        """
        algo = self.cfg.algo  # read once: OmegaConf lookups are slow in loops
        delta, damping = float(algo.kl_threshold), float(algo.cg_damping)
        accept_ratio, backtrack = float(algo.line_search_accept_ratio), float(algo.backtrack_coef)
        actor = self.actors[agent]
        params = [*actor.mean_net.parameters(), actor.std_param]  # fisher_vector_product's order
        old_params = parameters_to_vector(params).detach()
        inputs = actor.normalised(obs)  # once: the observations do not change within the update
        mean = actor(inputs)  # with its graph: the gradient and every product use it
        old_mean, old_log_std = mean.detach(), actor.log_std.detach().clone()

        def surrogate_of(mean: Tensor) -> tuple[Tensor, Tensor]:
            log_probs = gaussian_log_prob(actions, mean, actor.log_std)
            return (torch.exp(log_probs - old_log_probs) * weights).mean(), log_probs

        objective, _ = surrogate_of(mean)
        check_finite(objective, f"{M.LOSS_POLICY} of agent {agent}")
        grad = parameters_to_vector(torch.autograd.grad(objective, params, retain_graph=True))
        grad_norm = grad.norm()
        check_finite(grad_norm, f"{M.GRAD_NORM_ACTOR} of agent {agent}")
        fisher_product = fisher_vector_product(actor, obs, mean, damping)
        accepted, kl_new, new_log_probs = 0.0, 0.0, None
        step_dir = conjugate_gradient(fisher_product, grad, algo.cg_iters)
        curvature = step_dir @ fisher_product(step_dir)
        if torch.isfinite(curvature) and curvature > 0:
            full_step = torch.sqrt(2.0 * delta / curvature) * step_dir
            expected = float(grad @ full_step)
            fraction = 1.0
            with torch.no_grad():
                for _ in range(algo.line_search_steps):
                    vector_to_parameters(old_params + fraction * full_step, params)
                    trial_mean = actor(inputs)  # one pass for the surrogate and the KL
                    trial, new_log_probs = surrogate_of(trial_mean)
                    improvement = float(trial - objective)
                    kl_new = float(gaussian_kl(old_mean, old_log_std, trial_mean, actor.log_std).mean())
                    if (
                        kl_new < delta
                        and improvement > 0.0
                        and improvement > accept_ratio * fraction * expected
                    ):
                        accepted = 1.0
                        break
                    fraction *= backtrack
        with torch.no_grad():
            if not accepted:
                vector_to_parameters(old_params, params)
                kl_new, new_log_probs = 0.0, actor.log_prob(inputs, actions)
            assert new_log_probs is not None
            loss = -(torch.exp(new_log_probs - old_log_probs) * weights).mean()
            stats = {
                M.LOSS_POLICY: loss.item(),
                M.ENTROPY: actor.entropy().item(),
                M.GRAD_NORM_ACTOR: grad_norm.item(),
                M.KL_OLD: sample_kl(new_log_probs, old_log_probs).item(),
                TRUST_KL: kl_new,
                TRUST_ACCEPTED: accepted,
            }
            return ActorStep(stats, new_log_probs)
