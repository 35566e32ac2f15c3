"""The state side of the Eq. 11 estimate: state weights computed once per iteration.

Every term of Eq. 11 (madpo/divergence/eq11.py) is a weighted mean of the action kernel,
sum_ij w_ij A_ij, with weights w that depend only on the states and sum to one per term:
w_ij = rho_i * softmax_j(-|s_i - s_j|^2 / 2 sigma^2), where rho_i is proportional to 1 / sum_j S_ij (the
inverse kernel density of the sample's own state). The normalisers that this pulls out of the four logs
cancel exactly, so D = log M_pp + log M_qq - log M_pq - log M_qp with every M in (0, 1]. The weights
are the `StateGrams`, computed once per iteration in float64 with softmax, so no state kernel underflows
and no epsilon is needed anywhere: every row sum of a within-side Gram includes S_ii = 1, and the
softmax never divides by an underflowed cross sum.

`with_fixed_term` adds the fixed policy's own term, log M_qq, whose states and actions do not change
while an agent is optimised (without it, a fixed side with no gradient has its term computed once per
call).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from madpo.divergence import paths
from madpo.divergence._checks import check_points, check_sigma
from madpo.divergence.eq11 import squared_distances


class StateGrams(NamedTuple):
    """The state side of the Eq. 11 estimator for one pair of sample sets, computed once per iteration.

    Each weight matrix is a state Gram matrix divided by the row sums that Eq. 11 divides it by, then
    scaled to sum to one (the scale cancels between the four terms; see the module docstring). Each
    is laid out to multiply the action Gram of the same term elementwise: rows index pi's samples
    (n of them) and columns pi-bar's (m), except weight_qq [m, m].
    """

    sigma: float  # the state kernels' width
    weight_pp: Tensor  # [n, n]: S^p_ij / (sum_j S^p_ij)^2, normalised
    weight_qq: Tensor  # [m, m]: S^q_ij / (sum_j S^q_ij)^2, normalised
    weight_pq: Tensor  # [n, m]: S^pq_ij / (sum_j S^p_ij sum_j S^pq_ij), normalised
    weight_qp: Tensor  # [n, m]: the transpose of S^qp_ji / (sum_i S^q_ji sum_i S^qp_ji), normalised
    fixed_actions: Tensor | None = None  # pi-bar's actions, when its own term was cached
    log_fixed_term: Tensor | None = None  # log M_qq for those actions (a 0-dim tensor)
    # the kernel series' power sums of weight_pq and weight_qp for those actions, where the fixed term
    # took the series path (madpo/divergence/series.py)
    fixed_power_sums: tuple[Tensor, Tensor] | None = None
    fixed_action_sigma: float | None = None  # the action kernels' width the fixed term was cached for


def state_grams(
    states_p: Tensor,
    states_q: Tensor,
    sigma: float,
    *,
    actions_q: Tensor | None = None,
    dtype: torch.dtype | None = None,
) -> StateGrams:
    """The parameter-free part of `conditional_cs_divergence` for states_p [n, ds] and states_q [m, ds].

    `sigma`: the state kernels' width. Computed in float64 and stored in `dtype` (default: states_p's).
    Pass the same tensor for both sides when they share their states (MADPO's inter-agent term): the
    Gram is then computed once. With `actions_q` the fixed policy's own term is cached too, for action
    kernels of the same width (see `with_fixed_term`).
    """
    check_sigma(sigma)
    check_points("states_p", states_p)
    check_points("states_q", states_q)
    if states_p.shape[1] != states_q.shape[1]:
        raise ValueError(f"states_p has {states_p.shape[1]} dims but states_q has {states_q.shape[1]}")
    dtype = dtype or states_p.dtype
    neg_scale = -0.5 / sigma**2
    sp = states_p.detach().to(torch.float64)
    log_pp = squared_distances(sp, sp).mul_(neg_scale)
    rho_p = torch.softmax(-torch.logsumexp(log_pp, 1), 0)  # proportional to 1 / sum_j S^p_ij
    weight_pp = torch.softmax(log_pp, 1).mul_(rho_p[:, None])
    if states_q is states_p:
        weight = weight_pp.to(dtype)
        grams = StateGrams(sigma, weight, weight, weight, weight.T.contiguous())
    else:
        sq = states_q.detach().to(torch.float64)
        log_qq = squared_distances(sq, sq).mul_(neg_scale)
        rho_q = torch.softmax(-torch.logsumexp(log_qq, 1), 0)
        weight_qq = torch.softmax(log_qq, 1).mul_(rho_q[:, None])
        log_pq = squared_distances(sp, sq).mul_(neg_scale)
        weight_pq = torch.softmax(log_pq, 1).mul_(rho_p[:, None])
        weight_qp = torch.softmax(log_pq, 0).mul_(rho_q[None, :])
        grams = StateGrams(
            sigma, weight_pp.to(dtype), weight_qq.to(dtype), weight_pq.to(dtype), weight_qp.to(dtype)
        )
    return grams if actions_q is None else with_fixed_term(grams, actions_q)


def with_fixed_term(grams: StateGrams, actions_q: Tensor, action_sigma: float | None = None) -> StateGrams:
    """`grams` with pi-bar's own term (log M_qq) computed for its actions [m, da], for reuse.

    `action_sigma`: the action kernels' width (default: the state kernels', grams.sigma).

    pi-bar's states and actions are fixed while an agent is optimised, so its term is the same on
    every gradient step: caching it saves one of the three action kernel matrices per step. The
    state side is not recomputed, so one StateGrams can serve several agents, each with its own
    actions_q. Later calls of conditional_cs_divergence must pass this same actions_q and sigma.
    """
    check_points("actions_q", actions_q, rows=grams.weight_qq.shape[0])
    if actions_q.requires_grad:
        raise ValueError("actions_q requires grad: only a fixed policy's term can be cached")
    action_sigma = grams.sigma if action_sigma is None else action_sigma
    check_sigma(action_sigma)
    with torch.no_grad():
        log_fixed, sums = paths.fixed_term(grams, actions_q, 0.5 / action_sigma**2)
    return grams._replace(
        fixed_actions=actions_q,
        log_fixed_term=log_fixed,
        fixed_power_sums=sums,
        fixed_action_sigma=action_sigma,
    )
