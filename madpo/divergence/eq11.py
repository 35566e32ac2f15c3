"""Eq. 11 as the paper writes it: the conditional Cauchy-Schwarz divergence and its kernel estimate.

Read this module first; the rest of the package computes the same number faster and more accurately.

The conditional Cauchy-Schwarz (CS) divergence (paper Eq. 7, from Yu et al. 2023, "The conditional
Cauchy-Schwarz divergence ...") between the current policy pi (side `p`) and a fixed policy pi-bar
(side `q`) is estimated from samples (s, a) of each with Gaussian kernels of width sigma (Eq. 11):

    D = log sum_i [sum_j S^q_ij A^q_ij / (sum_j S^q_ij)^2]
        + log sum_i [sum_j S^p_ij A^p_ij / (sum_j S^p_ij)^2]
        - log sum_i [sum_j S^qp_ij A^qp_ij / (sum_j S^q_ij sum_j S^qp_ij)]
        - log sum_i [sum_j S^pq_ij A^pq_ij / (sum_j S^p_ij sum_j S^pq_ij)]

S are state Gram matrices, A action Gram matrices, within a side (S^p) or from one side's samples to the
other's (S^pq_ij = k(s^p_i - s^q_j)). In the cross terms the paper writes the second row sum as
sum_j S^p_ij; evaluated at a q-sample that is the kernel density of p's states, i.e. the row sum of the
cross Gram S^qp, which is what Yu et al. derive and what this package computes (the two agree when both
sides share their states, as MADPO's inter-agent term does).

Widths: Eq. 11 has one sigma for both kernels. The estimators here take the action kernels' width
`sigma` and, optionally, a separate `state_sigma` for the state kernels (default: sigma).

Scale: Eq. 11 estimates the second line of Eq. 7, -2 log int pq + log int p^2 + log int q^2 over
(s, a), which is twice the first line's -1/2 log((int pq)^2 / (int p^2 int q^2)) (the paper drops the
1/2 between the two lines; Principe's original CS divergence has no 1/2 either). The estimator follows
Eq. 11 as printed. The tests' closed forms named *_cs_divergence (tests/gaussian_closed_forms.py) use the
1/2 definition of Eq. 13 (the one Proposition 1 is stated for); `conditional_cs_limit` is on the
estimator's scale.

When sigma is large against the spread of the states (the paper's sigma = 1e3 on raw MaMuJoCo states
of norm ~12), every state kernel is ~1: the estimate compares the action marginals, and for policies
with actions of size ~1 it is of order (action difference)^2 / sigma^2 ~ 1e-9.

`eq11_reference` below is the transcription, term by term. Training runs
`conditional_cs_divergence` (madpo/divergence/estimator.py), which equals it (tests/test_divergence.py)
but rewrites every term as a weighted mean of the action kernel (madpo/divergence/state.py) and takes
one of three compute paths (madpo/divergence/paths.py).
"""

from __future__ import annotations

import torch
from torch import Tensor

from madpo.divergence._checks import check_sigma


def squared_distances(x: Tensor, y: Tensor) -> Tensor:
    """||x_i - y_j||^2 as an [n, m] matrix for x [n, d] and y [m, d], with no square root taken.

    One-dimensional points are subtracted directly (exact). Otherwise the expansion
    |x|^2 + |y|^2 - 2 x.y is used on points centred at x's mean: distances do not change under a common
    shift, and centring keeps the expansion from cancelling when points lie far from the origin.
    Rounding can still leave tiny negative values, which are clamped to 0.
    """
    if x.shape[1] == 1:
        return (x - y.reshape(1, -1)).square_()
    centre = x.mean(0, keepdim=True)
    x = x - centre
    y = y - centre
    out = torch.addmm(x.square().sum(1, keepdim=True), x, y.T, alpha=-2.0)
    return out.add_(y.square().sum(1).reshape(1, -1)).clamp_min_(0.0)


def gaussian_gram(x: Tensor, y: Tensor, sigma: float) -> Tensor:
    """The Gaussian kernel Gram matrix exp(-||x_i - y_j||^2 / (2 sigma^2)), shape [n, m]."""
    check_sigma(sigma)
    return squared_distances(x, y).mul_(-0.5 / sigma**2).exp_()


def eq11_reference(
    states_p: Tensor,
    actions_p: Tensor,
    states_q: Tensor,
    actions_q: Tensor,
    sigma: float,
    *,
    state_sigma: float | None = None,
) -> Tensor:
    """Eq. 11 transcribed term by term with its explicit Gram matrices, differentiable by autograd.

    `sigma` is the action kernels' width, `state_sigma` the state kernels' (default: sigma).

    The reference that conditional_cs_divergence is tested and benchmarked against: same value, but it
    builds all eight Gram matrices on every call, and in float32 it loses the small divergences of a
    large sigma to rounding; with a small sigma its cross row sums underflow and it returns nan.
    """
    state_sigma = sigma if state_sigma is None else state_sigma
    s_p, s_q, s_pq = (
        gaussian_gram(x, y, state_sigma)
        for x, y in ((states_p, states_p), (states_q, states_q), (states_p, states_q))
    )
    a_p, a_q, a_pq = (
        gaussian_gram(x, y, sigma)
        for x, y in ((actions_p, actions_p), (actions_q, actions_q), (actions_p, actions_q))
    )
    within_q = ((s_q * a_q).sum(1) / s_q.sum(1) ** 2).sum().log()
    within_p = ((s_p * a_p).sum(1) / s_p.sum(1) ** 2).sum().log()
    cross_qp = ((s_pq.T * a_pq.T).sum(1) / (s_q.sum(1) * s_pq.T.sum(1))).sum().log()
    cross_pq = ((s_pq * a_pq).sum(1) / (s_p.sum(1) * s_pq.sum(1))).sum().log()
    return within_q + within_p - cross_qp - cross_pq
