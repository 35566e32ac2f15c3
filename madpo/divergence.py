"""Divergence estimators of MADPO and the alternative incentives of the paper's Fig. 5.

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
cross Gram S^qp, which is what Yu et al. derive and what this module computes (the two agree when both
sides share their states, as MADPO's inter-agent term does).

Scale: Eq. 11 estimates the second line of Eq. 7, -2 log int pq + log int p^2 + log int q^2 over
(s, a), which is twice the first line's -1/2 log((int pq)^2 / (int p^2 int q^2)) (the paper drops the
1/2 between the two lines; Principe's original CS divergence has no 1/2 either). The estimator follows
Eq. 11 as printed. The tests' closed forms named *_cs_divergence (tests/gaussian_closed_forms.py) use the
1/2 definition of Eq. 13 (the one Proposition 1 is stated for); `conditional_cs_limit` is on the
estimator's scale.

How it is computed, and why:
- Every term is a weighted mean of the action kernel, sum_ij w_ij A_ij with weights w that depend only
  on the states and sum to one per term: w_ij = rho_i * softmax_j(-|s_i - s_j|^2 / 2 sigma^2), where
  rho_i is proportional to 1 / sum_j S_ij (the inverse kernel density of the sample's own state). The
  normalisers that this pulls out of the four logs cancel exactly, so D = log M_pp + log M_qq - log M_pq
  - log M_qp with every M in (0, 1]. The weights are the `StateGrams`, computed once per iteration in
  float64 with softmax, so no state kernel underflows and no epsilon is needed anywhere: every row sum
  of a within-side Gram includes S_ii = 1, and the softmax never divides by an underflowed cross sum.
- With M = 1 + sum_ij w_ij expm1(-|a_i - a_j|^2 / 2 sigma^2) each log is log1p of a sum that keeps its
  relative precision even when the kernels are all close to 1 (the paper's sigma = 1e3 with actions of
  size ~1 gives log M ~ -1e-7, which a plain float32 log(sum) would bury in rounding). When the
  overlap is tiny (M < 1e-4: far-apart actions at a small sigma) the term is taken in float64 log
  space instead.
- Per gradient step only the action side is computed, in one autograd node per estimate: pi's two
  action kernel matrices (its own and the cross one) are built once and yield the value and the
  analytic gradient of the whole combination together (the node keeps no [n, m] matrix for the
  backward pass), and `with_fixed_term` caches the fixed policy's own term, whose states and actions
  do not change while an agent is optimised (without it, a fixed side with no gradient has its term
  computed once per call). At MADPO's sizes (n = 128) the cost is mostly per-op overhead, so the node
  keeps its op count small (make bench-divergence compares it with autograd through `eq11_reference`).
- When every action pair is close against sigma (|a_i - b_j|^2 / 2 sigma^2 <= 1e-2: the paper's sigmas
  of 500-2000 always, sigma >= 15 for actions in [-1, 1]) and the actions are one-dimensional (every
  agent of HalfCheetah-6x1, Walker2d-6x1, Humanoid-17x1), no action kernel is built: expm1 is replaced
  by its Taylor polynomial (relative truncation error < 1e-10) and each weighted kernel mean becomes a
  contraction of power sums sum_j w_ij b_j^m, one matrix product per weight matrix. The fixed sides'
  power sums are cached with their own term, so a gradient step costs two products with pi's own
  weights instead of three [n, n] kernels (make bench-divergence times both forms side by side). It
  equals the kernel form to 1e-8 (tests/test_divergence.py).
- When sigma is large against the spread of the states (the paper's sigma = 1e3 on raw MaMuJoCo
  states of norm ~12), every state weight is uniform: the estimate compares the action marginals,
  and for policies with actions of size ~1 it is of order (action difference)^2 / sigma^2 ~ 1e-9.

Also here: the per-sample KL divergence and entropy of diagonal Gaussian policies (the `kl` and `entropy`
incentives), and the subsampling helper that picks the samples entering an estimate.
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor

# Below this value of a weighted kernel mean M the log1p form has lost too many digits (float32 expm1
# near -1 keeps ~1e-8 absolute precision); those rare terms are redone in float64 log space.
_LINEAR_FLOOR = 1e-4
_LOG_LINEAR_FLOOR = math.log(_LINEAR_FLOOR)
# The kernel series: when every pair's exponent u = |a_i - b_j|^2 / 2 sigma^2 is at most
# _SERIES_MAX_EXPONENT (the paper's sigma >= 500 always; sigma >= 15 for actions in [-1, 1]),
# expm1(-u) is its Taylor polynomial of _SERIES_ORDER terms, with a relative truncation error below
# u^4 / 120 < 1e-10. For one-dimensional actions sum_ij w_ij poly(u_ij) then expands into power sums
# Q_m(i) = sum_j w_ij (-b_j)^m, one matrix product per weight matrix, and no [n, m] matrix is built on
# a gradient step (the fixed sides' power sums are cached with their own term).
_SERIES_ORDER = 4
_SERIES_MAX_EXPONENT = 1e-2


# ---------------------------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------------------------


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
    _check_sigma(sigma)
    return squared_distances(x, y).mul_(-0.5 / sigma**2).exp_()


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
    # the kernel series' power sums of weight_pq and weight_qp for those actions, where the series
    # applies to them (see _SERIES_ORDER)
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

    Computed in float64 and stored in `dtype` (default: states_p's). Pass the same tensor for both
    sides when they share their states (MADPO's inter-agent term): the Gram is then computed once.
    With `actions_q` the fixed policy's own term is cached too (see `with_fixed_term`).
    """
    _check_sigma(sigma)
    _check_points("states_p", states_p)
    _check_points("states_q", states_q)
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
    actions_q. Later calls of conditional_cs_divergence must pass this same actions_q.
    """
    _check_points("actions_q", actions_q, rows=grams.weight_qq.shape[0])
    if actions_q.requires_grad:
        raise ValueError("actions_q requires grad: only a fixed policy's term can be cached")
    action_sigma = grams.sigma if action_sigma is None else action_sigma
    _check_sigma(action_sigma)
    scale = 0.5 / action_sigma**2
    grams = grams._replace(fixed_action_sigma=action_sigma)
    with torch.no_grad():
        if _series_applies(scale, actions_q):
            value_rows, _ = _series_rows(scale, actions_q)
            log_qq = _series_log_mean(value_rows, _power_sums(grams.weight_qq, actions_q))
            log_fixed = torch.tensor(log_qq, dtype=actions_q.dtype)
            sums = (_power_sums(grams.weight_pq, actions_q), _power_sums(grams.weight_qp, actions_q))
            return grams._replace(fixed_actions=actions_q, log_fixed_term=log_fixed, fixed_power_sums=sums)
        (log_fixed,) = _LogKernelMeans.apply(actions_q, actions_q, scale, grams.weight_qq)
    return grams._replace(fixed_actions=actions_q, log_fixed_term=log_fixed)


def _series_applies(scale: float, *points: Tensor) -> bool:
    """Whether the kernel series is accurate for every pair of these one-dimensional point sets."""
    if any(p.shape[1] != 1 for p in points):
        return False
    low = min(float(p.detach().min()) for p in points)
    high = max(float(p.detach().max()) for p in points)
    return scale * (high - low) ** 2 <= _SERIES_MAX_EXPONENT  # False for nan: the exact path says so


def _powers(x: Tensor) -> Tensor:
    """[2 order + 1, n] float64: x^0 .. x^(2 order) of one-dimensional points x [n, 1], one row each."""
    x = x.detach().to(torch.float64).reshape(1, -1)
    return torch.cat([torch.ones_like(x), x.expand(2 * _SERIES_ORDER, -1).cumprod(0)])


def _power_sums(weight: Tensor, b: Tensor) -> Tensor:
    """[2 order + 1, n] float64: Q[m, i] = sum_j weight_ij (-b_j)^m, as one product in weight's dtype.

    The powers are the rows of the product because MKL multiplies an [n, n] matrix by a few columns ten
    times slower than a few rows by it (measured at n = 1000).
    """
    return (_powers(-b).to(weight.dtype) @ weight.T).to(torch.float64)


@functools.lru_cache(maxsize=64)
def _series_coefficients(scale: float) -> tuple[Tensor, Tensor]:
    """C_value, C_grad [2 order + 1, 2 order + 1] float64 for a kernel width's scale = 1 / 2 sigma^2.

    With delta = a_i - b_j, expm1(-scale delta^2) ~ sum_k (-scale)^k delta^(2k) / k! and delta^p =
    sum_l binom(p, l) a_i^l (-b_j)^(p - l), so sum_j w_ij expm1(...) = sum_lm C_value[l, m] a_i^l Q[m, i]
    and its derivative in a_i is sum_lm C_grad[l, m] a_i^l Q[m, i].
    """
    size = 2 * _SERIES_ORDER + 1
    value = torch.zeros(size, size, dtype=torch.float64)
    grad = torch.zeros(size, size, dtype=torch.float64)
    for k in range(1, _SERIES_ORDER + 1):
        c = (-scale) ** k / math.factorial(k)
        for power in range(2 * k + 1):
            value[power, 2 * k - power] += c * math.comb(2 * k, power)
        for power in range(2 * k):
            grad[power, 2 * k - 1 - power] += c * 2 * k * math.comb(2 * k - 1, power)
    return value, grad


def _series_rows(scale: float, a: Tensor) -> tuple[Tensor, Tensor]:
    """[2 order + 1, n] each: the coefficient rows of the points a that contract with power sums Q into
    sum_j w_ij expm1(...) (the value rows) and its derivative in a_i (the gradient rows)."""
    value_coef, grad_coef = _series_coefficients(scale)
    powers = _powers(a)
    return value_coef.T @ powers, grad_coef.T @ powers


def _series_log_mean(value_rows: Tensor, power_sums: Tensor) -> float:
    """log M = log1p(sum_ij w_ij expm1(...)) of one weighted kernel mean, in float64."""
    return math.log1p(float((value_rows * power_sums).sum()))


# The keyword argument of conditional_cs_divergence shadows the function's name inside it.
_compute_state_grams = state_grams


# ---------------------------------------------------------------------------------------------------------
# The conditional CS divergence (Eq. 11)
# ---------------------------------------------------------------------------------------------------------


def _log_kernel_means(
    a: Tensor, b: Tensor, scale: float, weights: tuple[Tensor, ...], need_a: bool, need_b: bool
) -> tuple[list[Tensor], list[Tensor], list[Tensor]]:
    """log M_k = log sum_ij w^k_ij exp(-scale |a_i - b_j|^2) for each weight matrix w^k, with gradients.

    Returns the logs and, where asked for, d log M_k / da and d log M_k / db. The gradient of log M with
    respect to a_i is 2 scale sum_j g_ij (b_j - a_i) with g = w * kernel / M, which two matrix products
    give, so no [n, m] intermediate outlives the call.
    """
    neg = squared_distances(a, b).mul_(-scale)
    excess_kernel = torch.expm1(neg)
    logs, grad_a, grad_b = [], [], []
    for weight in weights:
        weight = weight.to(a.dtype)
        weighted = excess_kernel * weight
        # M - 1: every summand has the same sign, so the sum keeps expm1's relative precision.
        excess = weighted.sum()
        mean = 1.0 + excess.item()
        if mean > _LINEAR_FLOOR:
            log_mean = torch.log1p(excess)
            g = weighted.add_(weight)  # w * kernel; divided by M below, on the [n, d] products
        else:
            mean = 1.0
            logits = weight.to(torch.float64).log() + squared_distances(
                a.to(torch.float64), b.to(torch.float64)
            ).mul_(-scale)
            log_mean = torch.logsumexp(logits.flatten(), 0)
            g = torch.softmax(logits.flatten(), 0).reshape(logits.shape).to(a.dtype)  # already / M
        logs.append(log_mean.to(a.dtype))
        if need_a:
            ones = torch.ones(b.shape[0], 1, dtype=a.dtype)
            product = g @ torch.cat([b, ones], 1)  # [g b | row sums of g] in one pass
            grad_a.append((product[:, :-1] - a * product[:, -1:]).mul_(2 * scale / mean))
        if need_b:
            ones = torch.ones(a.shape[0], 1, dtype=a.dtype)
            product = g.T @ torch.cat([a, ones], 1)
            grad_b.append((product[:, :-1] - b * product[:, -1:]).mul_(2 * scale / mean))
    return logs, grad_a, grad_b


class _LogKernelMeans(torch.autograd.Function):
    """`_log_kernel_means` as an autograd node: the gradients come from the forward pass."""

    @staticmethod
    def forward(ctx, a: Tensor, b: Tensor, scale: float, *weights: Tensor) -> tuple[Tensor, ...]:
        logs, ctx.grad_a, ctx.grad_b = _log_kernel_means(
            a, b, scale, weights, ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        )
        return tuple(logs)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, *grad_logs: Tensor) -> tuple[Tensor | None, ...]:
        grad_a = sum(g * d for g, d in zip(grad_logs, ctx.grad_a, strict=True)) if ctx.grad_a else None
        grad_b = sum(g * d for g, d in zip(grad_logs, ctx.grad_b, strict=True)) if ctx.grad_b else None
        return (grad_a, grad_b, None) + (None,) * len(grad_logs)


def _current_side_terms_by_log(
    a: Tensor, b: Tensor, scale: float, weights: tuple[Tensor, Tensor, Tensor], need_a: bool, need_b: bool
) -> tuple[Tensor, Tensor | None, Tensor | None]:
    """log M_pp - log M_pq - log M_qp and its gradients, each term on its own (log space where needed)."""
    weight_pp, weight_pq, weight_qp = weights
    (log_pp,), own_a, own_b = _log_kernel_means(a, a, scale, (weight_pp,), need_a, need_a)
    (log_pq, log_qp), cross_a, cross_b = _log_kernel_means(
        a, b, scale, (weight_pq, weight_qp), need_a, need_b
    )
    grad_a = own_a[0] + own_b[0] - cross_a[0] - cross_a[1] if need_a else None
    grad_b = -(cross_b[0] + cross_b[1]) if need_b else None
    return log_pp - log_pq - log_qp, grad_a, grad_b


class _CurrentSideTerms(torch.autograd.Function):
    """log M_pp - log M_pq^k - log M_qp^k (+ the fixed log M_qq^k) for k fixed sides: Eq. 11 in pi's actions.

    One node for the estimates of pi against every fixed side (MADPO's inter and intra terms), with the
    gradients formed in the forward pass. pi's own term (its action kernel and the pull it exerts on a_i
    through its rows and its columns) is computed once and shared by all the estimates, which is what
    fusing them saves. For each fixed side the cross weights of both cross terms, each divided by its
    M, meet one kernel matrix, so a few matrix-vector products give the gradient. The logs are taken in
    the samples' dtype, as the fixed term's (identical sample sets then give exactly 0), and combined in
    float64. Where the kernel series applies (`_SERIES_ORDER`), `by_series` computes it all from power
    sums instead. Estimates with a kernel mean below _LINEAR_FLOOR go through `_log_kernel_means` (float64
    log space). Inputs: a, scale, the StateGrams and fixed logs (float or None) per side, then each
    side's actions b^k.
    """

    @staticmethod
    def forward(
        ctx,
        a: Tensor,
        scale: float,
        grams_per_side: tuple[StateGrams, ...],
        log_fixed_per_side: tuple[float | None, ...],
        *fixed_actions: Tensor,
    ) -> Tensor | tuple[Tensor, ...]:
        if not any(ctx.needs_input_grad[4:]) and _series_applies(scale, a, *fixed_actions):
            sides = (grams_per_side, log_fixed_per_side, fixed_actions)
            return _CurrentSideTerms.by_series(ctx, a, scale, *sides)
        need_a = ctx.needs_input_grad[0]
        weight_pp = grams_per_side[0].weight_pp
        weight_pp = weight_pp if weight_pp.dtype == a.dtype else weight_pp.to(a.dtype)
        excess_pp = squared_distances(a, a).mul_(-scale).expm1_()
        excess_pq = [squared_distances(a, b).mul_(-scale).expm1_() for b in fixed_actions]
        weights = []
        for grams in grams_per_side:
            weight_pq, weight_qp = grams.weight_pq, grams.weight_qp
            if weight_pq.dtype != a.dtype:
                weight_pq, weight_qp = weight_pq.to(a.dtype), weight_qp.to(a.dtype)
            weights.append((weight_pq, weight_qp))
        # M - 1 per term: every summand has the same sign, so each sum keeps expm1's relative precision.
        sums = [(excess_pp * weight_pp).sum()]
        for excess, (weight_pq, weight_qp) in zip(excess_pq, weights, strict=True):
            sums += [(excess * weight_pq).sum(), (excess * weight_qp).sum()]
        log_pp, *log_cross = torch.stack(sums).log1p_().tolist()
        scale_pp = 2.0 * scale * math.exp(-log_pp)
        own_pull = own_row_sums = None  # the own kernel's part of the gradient, shared by every estimate
        values, ctx.grad_a, ctx.grad_b = [], [], []
        for k, (log_fixed, b) in enumerate(zip(log_fixed_per_side, fixed_actions, strict=True)):
            need_b = ctx.needs_input_grad[4 + k]
            (weight_pq, weight_qp), log_pq, log_qp = weights[k], log_cross[2 * k], log_cross[2 * k + 1]
            fixed = 0.0 if log_fixed is None else log_fixed
            # `not >` catches nan too: a term's float32 weights can sum to 1 + 1e-7, so when all its
            # kernels underflow (actions at opposite corners at a small sigma) M - 1 < -1 and log1p is nan.
            if not all(log > _LOG_LINEAR_FLOOR for log in (log_pp, log_pq, log_qp)):
                value, grad_a, grad_b = _current_side_terms_by_log(
                    a, b, scale, (weight_pp, weight_pq, weight_qp), need_a, need_b
                )
                values.append(value + fixed)
                ctx.grad_a.append(grad_a)
                ctx.grad_b.append(grad_b)
                continue
            values.append(torch.tensor(log_pp - log_pq - log_qp + fixed, dtype=a.dtype))
            grad_a = grad_b = None
            if need_a or need_b:
                scale_pq = 2.0 * scale * math.exp(-log_pq)
                # g = (w_pq / M_pq + w_qp / M_qp) * kernel, here times M_pq; the excess is not needed any more
                cross = torch.add(weight_pq, weight_qp, alpha=math.exp(log_pq - log_qp)).mul_(
                    excess_pq[k].add_(1.0)
                )
                if need_a:
                    if own_pull is None:
                        own = excess_pp.add_(1.0).mul_(weight_pp)  # the excess is not needed any more
                        own = own + own.T  # a_i is a row and a column of its own kernel
                        own_pull, own_row_sums = torch.mm(own, a), own.sum(1, keepdim=True)
                    # d/da_i = 2 scale [sum_j g_ij (b_j - a_i)] per term, signed and divided by its M
                    pull = torch.addmm(own_pull, cross, b, beta=scale_pp, alpha=-scale_pq)
                    row_sums = torch.add(own_row_sums, cross.sum(1, keepdim=True), alpha=-scale_pq / scale_pp)
                    grad_a = torch.addcmul(pull, a, row_sums, value=-scale_pp)
                if need_b:
                    pull = torch.mm(cross.T, a)
                    grad_b = torch.addcmul(pull, b, cross.sum(0).unsqueeze(1), value=-1.0).mul_(-scale_pq)
            ctx.grad_a.append(grad_a)
            ctx.grad_b.append(grad_b)
        return values[0] if len(values) == 1 else tuple(values)  # a 1-tuple output costs autograd time

    @staticmethod
    def by_series(
        ctx,
        a: Tensor,
        scale: float,
        grams_per_side: tuple[StateGrams, ...],
        log_fixed_per_side: tuple[float | None, ...],
        fixed_actions: tuple[Tensor, ...],
    ) -> Tensor | tuple[Tensor, ...]:
        """The forward pass with the kernel series (one-dimensional actions, fixed sides without a gradient).

        Each M - 1 and its gradient in a are contractions of the power sums with the coefficient rows of
        pi's actions: one product of pi's own weights both ways per call, and the fixed sides' power sums
        from their cache. Sums and logs in float64.
        """
        need_a = ctx.needs_input_grad[0]
        value_rows, grad_rows = _series_rows(scale, a)
        weight_pp = grams_per_side[0].weight_pp
        own = _power_sums(weight_pp, a)
        log_pp = _series_log_mean(value_rows, own)
        if need_a:  # a_i is a row and a column of its own kernel
            own_grad = (grad_rows * (own + _power_sums(weight_pp.T, a))).sum(0).mul_(math.exp(-log_pp))
        values, ctx.grad_a, ctx.grad_b = [], [], []
        for grams, log_fixed, b in zip(grams_per_side, log_fixed_per_side, fixed_actions, strict=True):
            sums = grams.fixed_power_sums
            if sums is None:
                sums = (_power_sums(grams.weight_pq, b), _power_sums(grams.weight_qp, b))
            log_pq, log_qp = _series_log_mean(value_rows, sums[0]), _series_log_mean(value_rows, sums[1])
            fixed = 0.0 if log_fixed is None else log_fixed
            values.append(torch.tensor(log_pp - log_pq - log_qp + fixed, dtype=a.dtype))
            grad_a = None
            if need_a:
                cross = torch.add(sums[0], sums[1], alpha=math.exp(log_pq - log_qp)).mul_(grad_rows)
                grad_a = own_grad.sub(cross.sum(0), alpha=math.exp(-log_pq)).to(a.dtype).reshape(-1, 1)
            ctx.grad_a.append(grad_a)
            ctx.grad_b.append(None)
        return values[0] if len(values) == 1 else tuple(values)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, *grad_values: Tensor) -> tuple[Tensor | None, ...]:
        terms = [g * d for g, d in zip(grad_values, ctx.grad_a, strict=True) if d is not None]
        grad_a = sum(terms[1:], terms[0]) if terms else None
        grad_b = tuple(None if d is None else g * d for g, d in zip(grad_values, ctx.grad_b, strict=True))
        return (grad_a, None, None, None) + grad_b


def _fixed_side(
    states_p: Tensor,
    actions_p: Tensor,
    states_q: Tensor,
    actions_q: Tensor,
    sigma: float,
    state_sigma: float,
    grams: StateGrams | None,
) -> tuple[StateGrams, Tensor | None]:
    """Checks one pairing; returns its grams, with pi-bar's own term cached unless actions_q has a gradient.

    The second item is then log M_qq as a differentiable tensor (None when it was cached).
    """
    _check_points("states_q", states_q)
    _check_points("actions_q", actions_q, rows=states_q.shape[0])
    if actions_p.shape[1] != actions_q.shape[1]:
        raise ValueError(f"actions_p has {actions_p.shape[1]} dims but actions_q has {actions_q.shape[1]}")
    grams = grams if grams is not None else _compute_state_grams(states_p, states_q, state_sigma)
    _check_grams(grams, state_sigma, states_p.shape[0], states_q.shape[0])
    if grams.log_fixed_term is None:
        if actions_q.requires_grad:
            (log_qq,) = _LogKernelMeans.apply(actions_q, actions_q, 0.5 / sigma**2, grams.weight_qq)
            return grams, log_qq
        return with_fixed_term(grams, actions_q, sigma), None
    if not (grams.fixed_actions is actions_q or torch.equal(grams.fixed_actions, actions_q)):
        raise ValueError("actions_q differs from the actions_q that state_grams cached the fixed term for")
    if grams.fixed_action_sigma != sigma:
        raise ValueError(
            f"the fixed term was cached for action sigma={grams.fixed_action_sigma}, not sigma={sigma}"
        )
    return grams, None


def conditional_cs_divergence(
    states_p: Tensor,
    actions_p: Tensor,
    states_q: Tensor,
    actions_q: Tensor,
    sigma: float,
    *,
    state_grams: StateGrams | None = None,
    state_sigma: float | None = None,
) -> Tensor:
    """The Eq. 11 estimate of D_CS(pi(a|s) || pi-bar(a|s)) as a 0-dim tensor.

    p = the current policy pi: states_p [n, ds] and actions_p [n, da], differentiable in actions_p
    (reparameterised samples of pi at stored states); q = the fixed policy pi-bar: states_q [m, ds],
    actions_q [m, da]. `state_grams` = `state_grams(states_p, states_q, sigma)`, computed once per
    iteration and passed on every gradient step; without it the state side is computed here.
    `sigma` is the action kernels' width; `state_sigma` the state kernels' (default: sigma, as Eq. 11
    has one width for both). The estimate is symmetric in p and q and 0 for identical sample sets
    (exactly, or to float rounding of its terms where the kernel series applies).
    """
    sides = [(states_q, actions_q, state_grams)]
    return conditional_cs_divergences(states_p, actions_p, sides, sigma, state_sigma=state_sigma)[0]


def conditional_cs_divergences(
    states_p: Tensor,
    actions_p: Tensor,
    fixed_sides: Sequence[tuple[Tensor, Tensor, StateGrams | None]],
    sigma: float,
    *,
    state_sigma: float | None = None,
) -> tuple[Tensor, ...]:
    """`conditional_cs_divergence` of pi against several fixed policies at once, one value per fixed side.

    fixed_sides: (states_q, actions_q, state_grams) per fixed policy, as that function takes them. The
    estimates share pi's own kernel term and come from one autograd node, which is cheaper than one call
    per side (MADPO estimates the inter- and the intra-agent term of an agent with the same samples of
    pi). Every state_grams passed must be for these states_p (their weight_pp equal).
    """
    _check_sigma(sigma)
    state_sigma = sigma if state_sigma is None else state_sigma
    _check_sigma(state_sigma)
    _check_points("states_p", states_p)
    _check_points("actions_p", actions_p, rows=states_p.shape[0])
    if not fixed_sides:
        raise ValueError("fixed_sides is empty: give at least one (states_q, actions_q, state_grams)")
    prepared = [
        _fixed_side(states_p, actions_p, sq, aq, sigma, state_sigma, grams) for sq, aq, grams in fixed_sides
    ]
    weight_pp = prepared[0][0].weight_pp
    for k, (grams, _) in enumerate(prepared[1:], 1):
        if not (grams.weight_pp is weight_pp or torch.equal(grams.weight_pp, weight_pp)):
            raise ValueError(f"fixed side {k}'s state_grams are for other states_p than fixed side 0's")
    values = _CurrentSideTerms.apply(
        actions_p,
        0.5 / sigma**2,
        tuple(grams for grams, _ in prepared),
        tuple(None if grams.log_fixed_term is None else grams.log_fixed_term.item() for grams, _ in prepared),
        *(aq for _, aq, _ in fixed_sides),
    )
    values = (values,) if isinstance(values, Tensor) else values
    return tuple(v if log_qq is None else v + log_qq for v, (_, log_qq) in zip(values, prepared, strict=True))


def eq11_reference(
    states_p: Tensor, actions_p: Tensor, states_q: Tensor, actions_q: Tensor, sigma: float
) -> Tensor:
    """Eq. 11 transcribed term by term with its explicit Gram matrices, differentiable by autograd.

    The reference that conditional_cs_divergence is tested and benchmarked against: same value, but it
    builds all eight Gram matrices on every call, and in float32 it loses the small divergences of a
    large sigma to rounding; with a small sigma its cross row sums underflow and it returns nan.
    """
    s_p, s_q, s_pq = (
        gaussian_gram(x, y, sigma)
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


# ---------------------------------------------------------------------------------------------------------
# The KL and entropy incentives, and sample selection
# ---------------------------------------------------------------------------------------------------------


def gaussian_kl(mean_p: Tensor, log_std_p: Tensor, mean_q: Tensor, log_std_q: Tensor) -> Tensor:
    """KL(p || q) of diagonal Gaussians per sample, summed over the last (action) dim; broadcasts."""
    log_ratio = log_std_q - log_std_p
    var_ratio = torch.exp(-2.0 * log_ratio)  # var_p / var_q
    mean_term = ((mean_p - mean_q) * torch.exp(-log_std_q)).square()
    return (log_ratio + 0.5 * (var_ratio + mean_term) - 0.5).sum(-1)


def gaussian_entropy(log_std: Tensor) -> Tensor:
    """Shannon entropy of a diagonal Gaussian, summed over the last (action) dim."""
    return (log_std + 0.5 * math.log(2.0 * math.pi * math.e)).sum(-1)


def subsample_indices(n_total: int, n_samples: int, generator: torch.Generator) -> Tensor:
    """Sorted indices of min(n_samples, n_total) samples drawn without replacement from range(n_total).

    These are the batch samples that enter one divergence estimate (algo.divergence_samples of them);
    a batch smaller than that is used whole.
    """
    if n_total < 1:
        raise ValueError(f"n_total must be a positive number of samples, got {n_total}")
    if n_samples < 2:
        raise ValueError(f"n_samples must be at least 2 for a kernel estimate, got {n_samples}")
    if n_samples >= n_total:
        return torch.arange(n_total)
    return torch.randperm(n_total, generator=generator)[:n_samples].sort().values


# ---------------------------------------------------------------------------------------------------------
# Input checks (one-line messages)
# ---------------------------------------------------------------------------------------------------------


def _check_sigma(sigma: float) -> None:
    if not (isinstance(sigma, numbers.Real) and math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a positive finite kernel width, got {sigma!r}")


def _check_points(name: str, x: Tensor, rows: int | None = None) -> None:
    if not isinstance(x, Tensor) or x.dim() != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        shape = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
        raise ValueError(f"{name} must be a [samples, dims] tensor, got {shape}")
    if rows is not None and x.shape[0] != rows:
        raise ValueError(f"{name} has {x.shape[0]} samples but its states have {rows}")
    if not x.is_floating_point():
        raise ValueError(f"{name} must be floating point, got {x.dtype}")


def _check_grams(grams: StateGrams, sigma: float, n: int, m: int) -> None:
    if grams.sigma != sigma:
        raise ValueError(f"state_grams were computed for sigma={grams.sigma} but sigma={sigma} was given")
    if grams.weight_pq.shape != (n, m) or grams.weight_pp.shape != (n, n):
        raise ValueError(
            f"state_grams are for {grams.weight_pq.shape[0]} x {grams.weight_pq.shape[1]} samples "
            f"but the samples are {n} x {m}"
        )
