"""HATRPO (Kuba et al., 2022, "Trust Region Policy Optimisation in Multi-Agent Reinforcement Learning").

HAPPO's sequential scheme (madpo/algos/happo.py: order, the joint factor M of Eq. 2 folded in after each
agent, the critic trained once after all actors) with each agent's PPO epochs replaced by one trust-region
step, as HARL's hatrpo does:

    maximise  L(theta) = E[r_theta(a^i | o^i) M A]   subject to   E[KL(pi_old^i || pi_theta^i)] <= delta

- g = grad L at theta_old; x = F^-1 g by `cg_iters` conjugate-gradient steps on the Fisher-vector product
  F v = grad (grad KL . v) + cg_damping v (KL of the diagonal Gaussians in closed form, batch mean).
- Full step beta x, beta = sqrt(2 delta / x^T F x): the step reaching KL = delta on the quadratic model.
- Backtracking line search over `line_search_steps` fractions 1, b, b^2, ... (b = backtrack_coef): the first
  that keeps the measured KL < delta, improves L, and achieves more than `line_search_accept_ratio` of the
  linearly expected improvement is kept; if none does, the actor keeps its old parameters.

No entropy bonus (HARL's hatrpo has none); the whole batch is one step (no minibatches, no epochs).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from madpo import metrics as M
from madpo.algos.base import ExtraTerm, check_finite, register, sample_kl
from madpo.algos.happo import HAPPO
from madpo.divergence import gaussian_kl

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
        extra: ExtraTerm | None = None,
    ) -> dict[str, float]:
        """HAPPO's per-agent step, here one KL-constrained trust-region step on `weights` = M x advantage.

        HAPPO passes no ratio scale, clip or extra term; a trust region has no use for them.
        """
        algo = self.cfg.algo  # read once: OmegaConf lookups are slow in loops
        delta, damping = float(algo.kl_threshold), float(algo.cg_damping)
        accept_ratio, backtrack = float(algo.line_search_accept_ratio), float(algo.backtrack_coef)
        actor = self.actors[agent]
        params = [p for p in actor.parameters()]
        with torch.no_grad():
            old_mean, old_log_std = actor(obs), actor.log_std.detach().clone()
        old_params = parameters_to_vector(params).detach()

        def surrogate() -> Tensor:
            return (torch.exp(actor.log_prob(obs, actions) - old_log_probs) * weights).mean()

        def mean_kl() -> Tensor:
            return gaussian_kl(old_mean, old_log_std, actor(obs), actor.log_std).mean()

        objective = surrogate()
        check_finite(objective, f"{M.LOSS_POLICY} of agent {agent}")
        grad = parameters_to_vector(torch.autograd.grad(objective, params))
        grad_norm = grad.norm()
        check_finite(grad_norm, f"{M.GRAD_NORM_ACTOR} of agent {agent}")
        # d KL / d theta with its graph kept: each Fisher-vector product is then one backward pass
        kl_grad = parameters_to_vector(torch.autograd.grad(mean_kl(), params, create_graph=True))

        def fisher_product(v: Tensor) -> Tensor:
            hv = torch.autograd.grad(kl_grad @ v, params, retain_graph=True)
            return parameters_to_vector(hv) + damping * v

        accepted, kl_new = 0.0, 0.0
        step_dir = conjugate_gradient(fisher_product, grad, algo.cg_iters)
        curvature = step_dir @ fisher_product(step_dir)
        if torch.isfinite(curvature) and curvature > 0:
            full_step = torch.sqrt(2.0 * delta / curvature) * step_dir
            expected = float(grad @ full_step)
            fraction = 1.0
            with torch.no_grad():
                for _ in range(algo.line_search_steps):
                    vector_to_parameters(old_params + fraction * full_step, params)
                    improvement = float(surrogate() - objective)
                    kl_new = float(mean_kl())
                    if (
                        kl_new < delta
                        and improvement > 0.0
                        and improvement > accept_ratio * fraction * expected
                    ):
                        accepted = 1.0
                        break
                    fraction *= backtrack
        if not accepted:
            with torch.no_grad():
                vector_to_parameters(old_params, params)
            kl_new = 0.0
        with torch.no_grad():
            new_log_probs = actor.log_prob(obs, actions)
            loss = -(torch.exp(new_log_probs - old_log_probs) * weights).mean()
            return {
                M.LOSS_POLICY: loss.item(),
                M.ENTROPY: actor.entropy().item(),
                M.GRAD_NORM_ACTOR: grad_norm.item(),
                M.KL_OLD: sample_kl(new_log_probs, old_log_probs).item(),
                TRUST_KL: kl_new,
                TRUST_ACCEPTED: accepted,
            }
