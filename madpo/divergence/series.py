"""The kernel series: Eq. 11's kernel means without building an action kernel.

When every action pair is close against sigma (|a_i - b_j|^2 / 2 sigma^2 <= MAX_EXPONENT = 1e-2: the
paper's sigmas of 500-2000 always, sigma >= 15 for actions in [-1, 1]) and the actions are
one-dimensional (every agent of HalfCheetah-6x1, Walker2d-6x1, Humanoid-17x1), expm1 is replaced by its
Taylor polynomial of ORDER terms (relative truncation error below u^4 / 120 < 1e-10) and each weighted
kernel mean becomes a contraction of power sums Q_m(i) = sum_j w_ij (-b_j)^m, one matrix product per
weight matrix. The fixed sides' power sums are cached with their own term (madpo/divergence/state.py),
so a gradient step costs two products with pi's own weights instead of three [n, n] kernels (make
bench-divergence times both forms side by side). It equals the kernel form to 1e-8
(tests/test_divergence.py). Whether a call takes this path is decided in
madpo/divergence/paths.py (`choose_path`), with `applies` below.
"""

from __future__ import annotations

import functools
import math

import torch
from torch import Tensor

ORDER = 4  # terms of the Taylor polynomial of expm1
MAX_EXPONENT = 1e-2  # the largest exponent |a_i - b_j|^2 / 2 sigma^2 the polynomial is used for


def applies(scale: float, *points: Tensor) -> bool:
    """Whether the kernel series is accurate for every pair of these one-dimensional point sets.

    scale = 1 / 2 sigma^2 of the action kernels.
    """
    if any(p.shape[1] != 1 for p in points):
        return False
    low = min(float(p.detach().min()) for p in points)
    high = max(float(p.detach().max()) for p in points)
    return scale * (high - low) ** 2 <= MAX_EXPONENT  # False for nan: the exact path says so


def powers(x: Tensor) -> Tensor:
    """[2 order + 1, n] float64: x^0 .. x^(2 order) of one-dimensional points x [n, 1], one row each."""
    x = x.detach().to(torch.float64).reshape(1, -1)
    return torch.cat([torch.ones_like(x), x.expand(2 * ORDER, -1).cumprod(0)])


def power_sums(weight: Tensor, b: Tensor) -> Tensor:
    """[2 order + 1, n] float64: Q[m, i] = sum_j weight_ij (-b_j)^m, as one product in weight's dtype.

    The powers are the rows of the product because MKL multiplies an [n, n] matrix by a few columns ten
    times slower than a few rows by it (measured at n = 1000).
    """
    return (powers(-b).to(weight.dtype) @ weight.T).to(torch.float64)


@functools.lru_cache(maxsize=64)
def coefficients(scale: float) -> tuple[Tensor, Tensor]:
    """C_value, C_grad [2 order + 1, 2 order + 1] float64 for a kernel width's scale = 1 / 2 sigma^2.

    With delta = a_i - b_j, expm1(-scale delta^2) ~ sum_k (-scale)^k delta^(2k) / k! and delta^p =
    sum_l binom(p, l) a_i^l (-b_j)^(p - l), so sum_j w_ij expm1(...) = sum_lm C_value[l, m] a_i^l Q[m, i]
    and its derivative in a_i is sum_lm C_grad[l, m] a_i^l Q[m, i].
    """
    size = 2 * ORDER + 1
    value = torch.zeros(size, size, dtype=torch.float64)
    grad = torch.zeros(size, size, dtype=torch.float64)
    for k in range(1, ORDER + 1):
        c = (-scale) ** k / math.factorial(k)
        for power in range(2 * k + 1):
            value[power, 2 * k - power] += c * math.comb(2 * k, power)
        for power in range(2 * k):
            grad[power, 2 * k - 1 - power] += c * 2 * k * math.comb(2 * k - 1, power)
    return value, grad


def rows(scale: float, a: Tensor) -> tuple[Tensor, Tensor]:
    """[2 order + 1, n] each: the coefficient rows of the points a that contract with power sums Q into
    sum_j w_ij expm1(...) (the value rows) and its derivative in a_i (the gradient rows)."""
    value_coef, grad_coef = coefficients(scale)
    x = powers(a)
    return value_coef.T @ x, grad_coef.T @ x


def log_mean(value_rows: Tensor, sums: Tensor) -> float:
    """log M = log1p(sum_ij w_ij expm1(...)) of one weighted kernel mean, in float64."""
    return math.log1p(float((value_rows * sums).sum()))
