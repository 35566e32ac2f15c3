"""Closed forms for Gaussians: what the conditional CS estimator (madpo/divergence/) must converge to.

Test references only: the CS divergence and Renyi-2 entropy of Gaussians, the kernel-smoothed CS divergence,
and the large-sample limit of Eq. 11 for linear-Gaussian policies on Gaussian states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor


def _as64(x: Tensor | float | list) -> Tensor:
    return torch.as_tensor(x, dtype=torch.float64)


def _log_gaussian_overlap(mean_p: Tensor, mean_q: Tensor, cov_sum: Tensor) -> Tensor:
    """log of the integral of N(x; mean_p, C1) N(x; mean_q, C2) dx = log N(mean_p; mean_q, C1 + C2)."""
    dist = torch.distributions.MultivariateNormal(_as64(mean_q), covariance_matrix=_as64(cov_sum))
    return dist.log_prob(_as64(mean_p))


def gaussian_cs_divergence(mean_p: Tensor, cov_p: Tensor, mean_q: Tensor, cov_q: Tensor) -> float:
    """D_CS(N(mean_p, cov_p) || N(mean_q, cov_q)) = -log(int pq)^2 / (int p^2 int q^2) / 2, in closed form."""
    cov_p, cov_q = _as64(cov_p), _as64(cov_q)
    cross = _log_gaussian_overlap(mean_p, mean_q, cov_p + cov_q)
    self_p = _log_gaussian_overlap(mean_p, mean_p, 2 * cov_p)
    self_q = _log_gaussian_overlap(mean_q, mean_q, 2 * cov_q)
    return float(-cross + 0.5 * (self_p + self_q))


def gaussian_renyi2_entropy(cov: Tensor) -> float:
    """The order-2 Renyi entropy -log int p^2 of a Gaussian with covariance `cov` (mean-free)."""
    cov = _as64(cov)
    zero = torch.zeros(cov.shape[0], dtype=torch.float64)
    return float(-_log_gaussian_overlap(zero, zero, 2 * cov))


def smoothed_gaussian_cs_divergence(
    mean_p: Tensor, cov_p: Tensor, mean_q: Tensor, cov_q: Tensor, sigma: float
) -> float:
    """What the Eq. 11 estimator converges to for state-independent Gaussian policies.

    With kernel width sigma the estimator's kernel means converge to int p (q * k) with k the
    (unnormalised) Gaussian kernel of variance sigma^2; that is the overlap of N(mean, cov + sigma^2/2)
    densities, so the limit is the CS divergence of the policies smoothed by variance sigma^2 / 2 (not
    sigma^2: a Gram of width sigma is the plug-in of a density estimate of width sigma / sqrt 2). The
    state side cancels exactly in this case, whatever the state distributions (see conditional_cs_limit).
    This returns the 1/2 definition; the Eq. 11 estimate converges to twice this value.
    """
    assert math.isfinite(sigma) and sigma > 0, f"sigma must be a positive kernel width, got {sigma!r}"
    cov_p, cov_q = _as64(cov_p), _as64(cov_q)
    eye = torch.eye(cov_p.shape[0], dtype=torch.float64)
    return gaussian_cs_divergence(mean_p, cov_p + sigma**2 / 2 * eye, mean_q, cov_q + sigma**2 / 2 * eye)


@dataclass(frozen=True)
class LinearGaussianPolicy:
    """States s ~ N(state_mean, state_cov) and actions a | s ~ N(gain @ s + bias, action_cov).

    A policy whose mean depends on the state, with a closed-form limit of the Eq. 11 estimator.
    """

    state_mean: Tensor  # [ds]
    state_cov: Tensor  # [ds, ds]
    gain: Tensor  # [da, ds]
    bias: Tensor  # [da]
    action_cov: Tensor  # [da, da]

    def joint(self) -> tuple[Tensor, Tensor]:
        """Mean [ds + da] and covariance of the joint Gaussian of (s, a)."""
        m, c, w = _as64(self.state_mean), _as64(self.state_cov), _as64(self.gain)
        mean = torch.cat([m, w @ m + _as64(self.bias)])
        cross = w @ c
        cov = torch.cat(
            [torch.cat([c, cross.T], 1), torch.cat([cross, w @ c @ w.T + _as64(self.action_cov)], 1)], 0
        )
        return mean, cov

    def sample(self, n: int, generator: torch.Generator) -> tuple[Tensor, Tensor]:
        """n float64 samples: states [n, ds], actions [n, da]."""
        mean, cov = self.joint()
        chol = torch.linalg.cholesky(cov)
        z = torch.randn(n, mean.shape[0], generator=generator, dtype=torch.float64)
        joint = mean + z @ chol.T
        ds = _as64(self.state_mean).shape[0]
        return joint[:, :ds], joint[:, ds:]


def _log_integral_of_gaussian_ratio(factors: list[tuple[int, int, Tensor, Tensor]], dim: int) -> Tensor:
    """log of int prod_k N(z[:d_k]; mean_k, cov_k)^(sign_k) dz over z in R^dim.

    Each factor is (sign, d_k, mean_k, cov_k) on the first d_k coordinates of z. The integrand is the
    exponential of a quadratic form; the integral exists when its precision matrix is positive definite.
    """
    precision = torch.zeros(dim, dim, dtype=torch.float64)
    linear = torch.zeros(dim, dtype=torch.float64)
    const = torch.zeros((), dtype=torch.float64)
    for sign, d, mean, cov in factors:
        inv = torch.linalg.inv(cov)
        precision[:d, :d] += sign * inv
        linear[:d] += sign * inv @ mean
        const += sign * (-0.5 * mean @ inv @ mean - 0.5 * torch.logdet(2 * math.pi * cov))
    chol, info = torch.linalg.cholesky_ex(precision)
    if info != 0:
        raise ValueError("the integral diverges: its quadratic form is not negative definite")
    solved = torch.cholesky_solve(linear[:, None], chol)[:, 0]
    log_det = 2 * torch.log(torch.diagonal(chol)).sum()
    return const + 0.5 * linear @ solved + 0.5 * dim * math.log(2 * math.pi) - 0.5 * log_det


def conditional_cs_limit(
    policy_p: LinearGaussianPolicy, policy_q: LinearGaussianPolicy, sigma: float
) -> float:
    """The large-sample limit of the Eq. 11 estimate for two linear-Gaussian policies at kernel width sigma.

    The within term of p converges to T_pp = E_p[k_p(s, a) / k_p(s)^2] and the cross term read from p's
    samples to T_pq = E_p[k_q(s, a) / (k_p(s) k_q(s))], where k_p(s, a) = E_p[K(s - s') K(a - a')] and
    k_p(s) = E_p[K(s - s')] are the kernel-smoothed densities (Gaussians with sigma^2 added to the
    covariance; K is unnormalised, and its constants cancel between the four terms). Each T is a
    Gaussian integral. The limit is log T_pp + log T_qq - log T_pq - log T_qp; with zero gains it equals
    twice smoothed_gaussian_cs_divergence of the action distributions (on scale: madpo/divergence/eq11.py).
    """
    assert math.isfinite(sigma) and sigma > 0, f"sigma must be a positive kernel width, got {sigma!r}"
    ds = _as64(policy_p.state_mean).shape[0]
    parts = {}
    for name, policy in (("p", policy_p), ("q", policy_q)):
        mean, cov = policy.joint()
        eye = torch.eye(cov.shape[0], dtype=torch.float64)
        parts[name] = (mean, cov, cov + sigma**2 * eye)

    def log_term(sample: str, numerator: str, other: str) -> Tensor:
        mean, cov, _ = parts[sample]
        num_mean, _, num_cov = parts[numerator]
        factors = [(1, mean.shape[0], mean, cov), (1, mean.shape[0], num_mean, num_cov)]
        for side in (sample, other):
            side_mean, _, side_cov = parts[side]
            factors.append((-1, ds, side_mean[:ds], side_cov[:ds, :ds]))
        return _log_integral_of_gaussian_ratio(factors, mean.shape[0])

    total = (
        log_term("p", "p", "p") + log_term("q", "q", "q") - log_term("p", "q", "q") - log_term("q", "p", "p")
    )
    return float(total)
