"""Input checks of the estimators, each failing with a one-line ValueError."""

from __future__ import annotations

import math
import numbers
from typing import TYPE_CHECKING

from torch import Tensor

if TYPE_CHECKING:
    from madpo.divergence.state import StateGrams


def check_sigma(sigma: float) -> None:
    if not (isinstance(sigma, numbers.Real) and math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a positive finite kernel width, got {sigma!r}")


def check_points(name: str, x: Tensor, rows: int | None = None) -> None:
    if not isinstance(x, Tensor) or x.dim() != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        shape = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
        raise ValueError(f"{name} must be a [samples, dims] tensor, got {shape}")
    if rows is not None and x.shape[0] != rows:
        raise ValueError(f"{name} has {x.shape[0]} samples but its states have {rows}")
    if not x.is_floating_point():
        raise ValueError(f"{name} must be floating point, got {x.dtype}")


def check_grams(grams: StateGrams, sigma: float, n: int, m: int) -> None:
    if grams.sigma != sigma:
        raise ValueError(f"state_grams were computed for sigma={grams.sigma} but sigma={sigma} was given")
    if grams.weight_pq.shape != (n, m) or grams.weight_pp.shape != (n, n):
        raise ValueError(
            f"state_grams are for {grams.weight_pq.shape[0]} x {grams.weight_pq.shape[1]} samples "
            f"but the samples are {n} x {m}"
        )
