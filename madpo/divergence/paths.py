"""The fast paths of the Eq. 11 estimate in pi's actions, and the one place that picks between them.

With the state side's weights (madpo/divergence/state.py) every term of Eq. 11 is a weighted mean of the
action kernel, M = sum_ij w_ij exp(-|a_i - b_j|^2 / 2 sigma^2) in (0, 1], and the estimate is
D = log M_pp + log M_qq - log M_pq - log M_qp. A term is computed along one of three paths, and
`choose_path` decides which, for every caller:

- LOG1P (the kernel path): M = 1 + sum_ij w_ij expm1(-|a_i - b_j|^2 / 2 sigma^2), so each log is log1p
  of a sum that keeps its relative precision even when the kernels are all close to 1 (the paper's
  sigma = 1e3 with actions of size ~1 gives log M ~ -1e-7, which a plain float32 log(sum) would bury in
  rounding).
- LOG_SPACE: when the overlap is tiny (M < LINEAR_FLOOR = 1e-4: far-apart actions at a small sigma)
  the log1p form has lost its digits, and the term is redone in float64 log space (logsumexp).
- SERIES: for one-dimensional actions that are all close against sigma no action kernel is built; see
  madpo/divergence/series.py.

Per gradient step only the action side is computed, in one autograd node per call (`CurrentSideTerms`):
pi's two action kernel matrices (its own and the cross one) are built once and yield the value and the
analytic gradient of the whole combination together (the node keeps no [n, m] matrix for the backward
pass), and `fixed_term` gives the fixed policy's own term, whose states and actions do not change while
an agent is optimised, for `with_fixed_term` to cache. At MADPO's sizes (n = 128) the cost is mostly
per-op overhead, so the node keeps its op count small (make bench-divergence compares it with autograd
through `eq11_reference`).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import torch
from torch import Tensor

from madpo.divergence import series
from madpo.divergence.eq11 import squared_distances

if TYPE_CHECKING:
    from madpo.divergence.state import StateGrams

# Below this value of a weighted kernel mean M the log1p form has lost too many digits (float32 expm1
# near -1 keeps ~1e-8 absolute precision); those rare terms are redone in float64 log space.
LINEAR_FLOOR = 1e-4
LOG_LINEAR_FLOOR = math.log(LINEAR_FLOOR)


class Path(enum.Enum):
    """How the kernel means of an estimate are computed."""

    SERIES = "the kernel series (power sums, no action kernel built)"
    LOG1P = "log1p of weighted means of expm1 of the action kernels"
    LOG_SPACE = "float64 log space (logsumexp of the weighted action kernels)"


class Choice(NamedTuple):
    """What `choose_path` answers: the path and, in words, why."""

    path: Path
    reason: str


def choose_path(
    scale: float,
    actions: Sequence[Tensor],
    *,
    fixed_grad: bool = False,
    log_means: Sequence[float] | None = None,
) -> Choice:
    """The path an estimate takes and why; every path decision of the package is made here.

    scale = 1 / 2 sigma^2 of the action kernels; actions: the action sets whose pairs the kernels
    compare (pi's and the fixed sides'). Asked first, before any kernel is built:
    - SERIES where no fixed side's actions need a gradient (the series gives pi's only) and the series
      is accurate for every pair (`series.applies`: one-dimensional actions, every exponent
      |a_i - b_j|^2 / 2 sigma^2 at most series.MAX_EXPONENT);
    - LOG1P otherwise.
    The LOG1P path then asks again with the log kernel means it found (`log_means`, in the samples'
    dtype), and the answer is:
    - LOG_SPACE where any of them is not above log(LINEAR_FLOOR), nan included (a term's float32 weights
      can sum to 1 + 1e-7, so when all its kernels underflow, actions at opposite corners at a small
      sigma, M - 1 < -1 and log1p is nan): those terms are redone in float64 log space;
    - LOG1P otherwise: the logs stand.
    """
    if log_means is not None:
        if all(log > LOG_LINEAR_FLOOR for log in log_means):  # a nan fails `>`: LOG_SPACE
            return Choice(Path.LOG1P, "every kernel mean is above the floor")
        return Choice(Path.LOG_SPACE, "a kernel mean is below the floor, where log1p has lost its digits")
    if fixed_grad:
        return Choice(Path.LOG1P, "a fixed side's actions need a gradient, which the series does not give")
    if not series.applies(scale, *actions):
        return Choice(Path.LOG1P, "the actions are not one-dimensional or not close enough for the series")
    return Choice(Path.SERIES, "one-dimensional actions, all close against sigma")


# ---------------------------------------------------------------------------------------------------------
# LOG1P and LOG_SPACE, one weighted kernel mean at a time
# ---------------------------------------------------------------------------------------------------------


def log_kernel_means(
    a: Tensor, b: Tensor, scale: float, weights: tuple[Tensor, ...], need_a: bool, need_b: bool
) -> tuple[list[Tensor], list[Tensor], list[Tensor]]:
    """log M_k = log sum_ij w^k_ij exp(-scale |a_i - b_j|^2) for each weight matrix w^k, with gradients.

    Each M_k by log1p, or in float64 log space where `choose_path` says so. Returns the logs and, where
    asked for, d log M_k / da and d log M_k / db. The gradient of log M with respect to a_i is
    2 scale sum_j g_ij (b_j - a_i) with g = w * kernel / M, which two matrix products give, so no
    [n, m] intermediate outlives the call.
    """
    neg = squared_distances(a, b).mul_(-scale)
    excess_kernel = torch.expm1(neg)
    logs, grad_a, grad_b = [], [], []
    for weight in weights:
        weight = weight.to(a.dtype)
        weighted = excess_kernel * weight
        # M - 1: every summand has the same sign, so the sum keeps expm1's relative precision.
        excess = weighted.sum()
        log_mean = torch.log1p(excess)
        if choose_path(scale, (a, b), log_means=(log_mean.item(),)).path is Path.LOG1P:
            mean = 1.0 + excess.item()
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


class LogKernelMeans(torch.autograd.Function):
    """`log_kernel_means` as an autograd node: the gradients come from the forward pass."""

    @staticmethod
    def forward(ctx, a: Tensor, b: Tensor, scale: float, *weights: Tensor) -> tuple[Tensor, ...]:
        logs, ctx.grad_a, ctx.grad_b = log_kernel_means(
            a, b, scale, weights, ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        )
        return tuple(logs)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, *grad_logs: Tensor) -> tuple[Tensor | None, ...]:
        grad_a = sum(g * d for g, d in zip(grad_logs, ctx.grad_a, strict=True)) if ctx.grad_a else None
        grad_b = sum(g * d for g, d in zip(grad_logs, ctx.grad_b, strict=True)) if ctx.grad_b else None
        return (grad_a, grad_b, None) + (None,) * len(grad_logs)


def fixed_term(
    grams: StateGrams, actions_q: Tensor, scale: float
) -> tuple[Tensor, tuple[Tensor, Tensor] | None]:
    """log M_qq, pi-bar's own term for its actions (a 0-dim tensor, differentiable where actions_q has a
    gradient), and, where it took the SERIES path, the power sums of grams.weight_pq and weight_qp for
    those actions, which a later estimate on the series path reuses (None otherwise)."""
    if choose_path(scale, (actions_q,), fixed_grad=actions_q.requires_grad).path is Path.SERIES:
        value_rows, _ = series.rows(scale, actions_q)
        log_qq = series.log_mean(value_rows, series.power_sums(grams.weight_qq, actions_q))
        log_fixed = torch.tensor(log_qq, dtype=actions_q.dtype)
        sums = (series.power_sums(grams.weight_pq, actions_q), series.power_sums(grams.weight_qp, actions_q))
        return log_fixed, sums
    (log_fixed,) = LogKernelMeans.apply(actions_q, actions_q, scale, grams.weight_qq)
    return log_fixed, None


# ---------------------------------------------------------------------------------------------------------
# The estimate in pi's actions: one node for every fixed side
# ---------------------------------------------------------------------------------------------------------


class CurrentSideTerms(torch.autograd.Function):
    """log M_pp - log M_pq^k - log M_qp^k (+ the fixed log M_qq^k) for k fixed sides: Eq. 11 in pi's actions.

    One node for the estimates of pi against every fixed side (MADPO's inter and intra terms), with the
    gradients formed in the forward pass, along the path `choose_path` picks: `_by_kernels` (LOG1P, with
    LOG_SPACE for the estimates that need it) or `_by_series` (SERIES). Inputs: a, scale, the StateGrams
    and fixed logs (float or None) per side, then each side's actions b^k.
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
        choice = choose_path(scale, (a, *fixed_actions), fixed_grad=any(ctx.needs_input_grad[4:]))
        sides = (grams_per_side, log_fixed_per_side, fixed_actions)
        if choice.path is Path.SERIES:
            return _by_series(ctx, a, scale, *sides)
        return _by_kernels(ctx, a, scale, *sides)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, *grad_values: Tensor) -> tuple[Tensor | None, ...]:
        terms = [g * d for g, d in zip(grad_values, ctx.grad_a, strict=True) if d is not None]
        grad_a = sum(terms[1:], terms[0]) if terms else None
        grad_b = tuple(None if d is None else g * d for g, d in zip(grad_values, ctx.grad_b, strict=True))
        return (grad_a, None, None, None) + grad_b


def _by_kernels(
    ctx,
    a: Tensor,
    scale: float,
    grams_per_side: tuple[StateGrams, ...],
    log_fixed_per_side: tuple[float | None, ...],
    fixed_actions: tuple[Tensor, ...],
) -> Tensor | tuple[Tensor, ...]:
    """The forward pass with the action kernels built (LOG1P; LOG_SPACE per estimate where it is needed).

    pi's own term (its action kernel and the pull it exerts on a_i through its rows and its columns) is
    computed once and shared by all the estimates, which is what fusing them saves. For each fixed side
    the cross weights of both cross terms, each divided by its M, meet one kernel matrix, so a few
    matrix-vector products give the gradient. The logs are taken in the samples' dtype, as the fixed
    term's (identical sample sets then give exactly 0), and combined in float64.
    """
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
        choice = choose_path(scale, (a, b), log_means=(log_pp, log_pq, log_qp))
        if choice.path is Path.LOG_SPACE:
            value, grad_a, grad_b = _by_log_space(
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


def _by_log_space(
    a: Tensor, b: Tensor, scale: float, weights: tuple[Tensor, Tensor, Tensor], need_a: bool, need_b: bool
) -> tuple[Tensor, Tensor | None, Tensor | None]:
    """log M_pp - log M_pq - log M_qp and its gradients, each term on its own (LOG_SPACE where needed)."""
    weight_pp, weight_pq, weight_qp = weights
    (log_pp,), own_a, own_b = log_kernel_means(a, a, scale, (weight_pp,), need_a, need_a)
    (log_pq, log_qp), cross_a, cross_b = log_kernel_means(a, b, scale, (weight_pq, weight_qp), need_a, need_b)
    grad_a = own_a[0] + own_b[0] - cross_a[0] - cross_a[1] if need_a else None
    grad_b = -(cross_b[0] + cross_b[1]) if need_b else None
    return log_pp - log_pq - log_qp, grad_a, grad_b


def _by_series(
    ctx,
    a: Tensor,
    scale: float,
    grams_per_side: tuple[StateGrams, ...],
    log_fixed_per_side: tuple[float | None, ...],
    fixed_actions: tuple[Tensor, ...],
) -> Tensor | tuple[Tensor, ...]:
    """The forward pass with the kernel series (SERIES: 1-d actions, fixed sides without a gradient).

    Each M - 1 and its gradient in a are contractions of the power sums with the coefficient rows of
    pi's actions: one product of pi's own weights both ways per call, and the fixed sides' power sums
    from their cache (computed here where the fixed term was not cached on the series path). Sums and
    logs in float64.
    """
    need_a = ctx.needs_input_grad[0]
    value_rows, grad_rows = series.rows(scale, a)
    weight_pp = grams_per_side[0].weight_pp
    own = series.power_sums(weight_pp, a)
    log_pp = series.log_mean(value_rows, own)
    if need_a:  # a_i is a row and a column of its own kernel
        own_grad = (grad_rows * (own + series.power_sums(weight_pp.T, a))).sum(0).mul_(math.exp(-log_pp))
    values, ctx.grad_a, ctx.grad_b = [], [], []
    for grams, log_fixed, b in zip(grams_per_side, log_fixed_per_side, fixed_actions, strict=True):
        sums = grams.fixed_power_sums
        if sums is None:
            sums = (series.power_sums(grams.weight_pq, b), series.power_sums(grams.weight_qp, b))
        log_pq, log_qp = series.log_mean(value_rows, sums[0]), series.log_mean(value_rows, sums[1])
        fixed = 0.0 if log_fixed is None else log_fixed
        values.append(torch.tensor(log_pp - log_pq - log_qp + fixed, dtype=a.dtype))
        grad_a = None
        if need_a:
            cross = torch.add(sums[0], sums[1], alpha=math.exp(log_pq - log_qp)).mul_(grad_rows)
            grad_a = own_grad.sub(cross.sum(0), alpha=math.exp(-log_pq)).to(a.dtype).reshape(-1, 1)
        ctx.grad_a.append(grad_a)
        ctx.grad_b.append(None)
    return values[0] if len(values) == 1 else tuple(values)
