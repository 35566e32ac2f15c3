"""Stratified-bootstrap interval estimates, computed like rliable but vectorised over replications.

rliable (Agarwal et al., 2021) resamples the runs of each task independently (`StratifiedBootstrap`)
and takes percentile intervals with `arch`. Its loop calls the statistic once per replication in
Python, which costs ~0.15 ms a replication: the 50 000 replications it recommends for aggregate
metrics take ~7 s per algorithm, and a curve with a confidence band at every step point takes far
longer. Here the same resampling is drawn in blocks and the statistics are evaluated on whole blocks
at once.

Equal to rliable on complete data: the run indices are drawn from a `numpy.random.RandomState` with
the same calls, in the same order and shapes, as `rliable.library.StratifiedBootstrap.update_indices`
(which uses numpy's legacy global generator, ignoring its own `random_state`), and the interval is
`arch`'s percentile interval. tests/test_report_stats.py checks the results against direct rliable
calls with the same seed. Each estimate seeds its own generator, so adding an algorithm to a report
does not change another algorithm's intervals.

Each estimate also carries its bootstrap standard error, the standard deviation of its replications
(what a minimum detectable effect is computed from: `minimum_detectable_effect`).

Ragged data (fewer runs in some task, or runs that do not reach a step point) is given as NaN. A
column of (task, step) with k < n available runs is resampled k times from those k runs, so no run
is dropped and none is counted twice; rliable itself needs equal run counts.

Default replications follow rliable's README: 50 000 for aggregate metrics, 2 000 for probability of
improvement, 2 000 for performance profiles (`create_performance_profile`'s default). Curves use
2 000 per step point (see CURVE_REPS).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

CI_SIZE = 0.95
AGGREGATE_REPS = 50_000
IMPROVEMENT_REPS = 2_000
PROFILE_REPS = 2_000
# Per step point of a curve. rliable's README uses 50 000 for its Atari 100k curves; at 100 points,
# 5 algorithms and 4 panels that is ~10^10 resampled values, minutes on 2 cores. With 2 000
# replications the Monte-Carlo error of a 2.5 % / 97.5 % bootstrap quantile is ~1 % of the band
# width (binomial standard error of a 2.5 % tail estimated from 2 000 draws), invisible in a plot.
CURVE_REPS = 2_000
# Resampled values held in memory at once.
_BLOCK_VALUES = 4_000_000

AGGREGATE_NAMES = ("Median", "IQM", "Mean", "Optimality gap")

# A statistic maps a block of resamples [B, runs, tasks, *points] to [B, *outputs].
Statistic = Callable[[np.ndarray], np.ndarray]
PairStatistic = Callable[[np.ndarray, np.ndarray], np.ndarray]


class StatsError(ValueError):
    """Scores that cannot be bootstrapped; the message is one line."""


@dataclass(frozen=True)
class Estimate:
    """A point estimate and its percentile confidence interval, arrays of the statistic's shape, and the
    bootstrap standard error (the standard deviation of the replications; None where not bootstrapped)."""

    point: np.ndarray
    low: np.ndarray
    high: np.ndarray
    reps: int
    se: np.ndarray | None = None


# ---------------------------------------------------------------- statistics (NaN = missing run)


def _count(x: np.ndarray, axis: int | tuple[int, ...]) -> np.ndarray:
    return np.sum(~np.isnan(x), axis=axis)


def _nanmean(x: np.ndarray, axis: int | tuple[int, ...]) -> np.ndarray:
    if not np.isnan(x).any():
        return np.mean(x, axis=axis)
    count = _count(x, axis)
    total = np.sum(np.where(np.isnan(x), 0.0, x), axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def iqm(block: np.ndarray) -> np.ndarray:
    """Interquartile mean over all runs and tasks (rliable `aggregate_iqm`, scipy's 25 % trim_mean).

    [B, runs, tasks, *points] -> [B, *points]."""
    b, runs, tasks = block.shape[:3]
    flat = np.moveaxis(block.reshape(b, runs * tasks, *block.shape[3:]), 1, -1)
    ordered = np.sort(flat, axis=-1)  # NaN sorts last
    if not np.isnan(ordered[..., -1]).any():  # complete: the same trimmed mean everywhere
        lower = int(0.25 * ordered.shape[-1])
        return np.mean(ordered[..., lower : ordered.shape[-1] - lower], axis=-1)
    count = _count(ordered, -1)
    lower = (0.25 * count).astype(int)  # scipy: int(proportiontocut * nobs)
    upper = count - lower
    cumulative = np.cumsum(np.where(np.isnan(ordered), 0.0, ordered), axis=-1)
    cumulative = np.concatenate([np.zeros((*cumulative.shape[:-1], 1)), cumulative], axis=-1)
    total = np.take_along_axis(cumulative, upper[..., None], -1) - np.take_along_axis(
        cumulative, lower[..., None], -1
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total[..., 0] / np.maximum(upper - lower, 1), np.nan)


def mean(block: np.ndarray) -> np.ndarray:
    """Mean over tasks of the per-task mean over runs (rliable `aggregate_mean`)."""
    return np.mean(_nanmean(block, 1), axis=1)


def median(block: np.ndarray) -> np.ndarray:
    """Median over tasks of the per-task mean over runs (rliable `aggregate_median`)."""
    return np.median(_nanmean(block, 1), axis=1)


def optimality_gap(block: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """gamma minus the mean of scores clipped at gamma, over all runs and tasks (rliable)."""
    return gamma - _nanmean(np.minimum(block, gamma), (1, 2))


def aggregates(block: np.ndarray) -> np.ndarray:
    """[B, runs, tasks] -> [B, 4]: AGGREGATE_NAMES, in that order."""
    return np.stack([median(block), iqm(block), mean(block), optimality_gap(block)], axis=-1)


def score_distribution(taus: np.ndarray) -> Statistic:
    """Performance profile: the share of all runs (over tasks) whose score exceeds each tau."""

    def profile(block: np.ndarray) -> np.ndarray:
        b = block.shape[0]
        flat = block.reshape(b, -1)
        above = np.sum(flat[:, :, None] > taus[None, None, :], axis=1)
        return above / np.maximum(_count(flat, 1), 1)[:, None]

    return profile


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) per task (Mann-Whitney U / (n_x n_y), ties half), averaged over tasks (rliable).

    x: [B, runs_x, tasks], y: [B, runs_y, tasks] -> [B, 1]."""
    greater = x[:, :, None, :] > y[:, None, :, :]
    ties = x[:, :, None, :] == y[:, None, :, :]
    wins = np.sum(greater + 0.5 * ties, axis=(1, 2))
    pairs = _count(x, 1) * _count(y, 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_task = np.where(pairs > 0, wins / np.maximum(pairs, 1), np.nan)
    return np.mean(per_task, axis=1, keepdims=True)


def difference(statistic: Statistic) -> PairStatistic:
    """statistic(x) - statistic(y) on two independently resampled score arrays: with
    `paired_interval_estimate`, rliable's interval for the difference between two algorithms."""

    def diff(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return statistic(x) - statistic(y)

    return diff


def minimum_detectable_effect(se: np.ndarray | float, alpha: float = 0.05, power: float = 0.8) -> np.ndarray:
    """The smallest true difference a two-sided level-`alpha` z test on an estimate with standard error `se`
    detects with probability `power`: (z_{1 - alpha/2} + z_power) * se (2.80 * se at 5 % and 80 %)."""
    normal = NormalDist()
    return (normal.inv_cdf(1.0 - alpha / 2) + normal.inv_cdf(power)) * np.asarray(se, dtype=float)


# ---------------------------------------------------------------- resampling


def _valid_first(scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Move each column's available runs to the front (stable order) and count them."""
    order = np.argsort(np.isnan(scores), axis=0, kind="stable")
    return np.take_along_axis(scores, order, 0), _count(scores, 0)


def _check_scores(scores: np.ndarray, what: str) -> np.ndarray:
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim < 2:
        raise StatsError(f"{what}: scores must be [runs, tasks, ...], got shape {scores.shape}")
    if scores.shape[0] == 0 or scores.shape[1] == 0:
        raise StatsError(f"{what}: no runs or no tasks (shape {scores.shape})")
    if np.isinf(scores).any():
        raise StatsError(f"{what}: scores contain infinite values")
    return scores


class _Resampler:
    """Draws rliable's stratified run indices for one score array, block by block."""

    def __init__(self, scores: np.ndarray) -> None:
        self.scores, self.counts = _valid_first(scores)
        self.n_runs = scores.shape[0]
        self.complete = bool(np.all(self.counts == self.n_runs))
        # Column coordinates for fancy indexing: rliable's ogrid strata.
        self.strata = np.ogrid[tuple(slice(n) for n in (0, *scores.shape[1:]))][1:]
        self.rows = np.arange(self.n_runs).reshape(-1, *([1] * (scores.ndim - 1)))

    def draw(self, rng: np.random.RandomState, reps: int) -> np.ndarray:
        shape = (reps, *self.scores.shape)
        if self.complete:
            # The same stream as `reps` calls of np.random.choice(n_runs, shape[1:]).
            index = rng.choice(self.n_runs, shape, replace=True)
            return self.scores[(index, *self.strata)]
        index = rng.randint(0, np.broadcast_to(np.maximum(self.counts, 1), shape))
        block = self.scores[(index, *self.strata)]
        block[:, np.broadcast_to(self.rows >= self.counts, self.scores.shape)] = np.nan
        return block


def _percentile_interval(results: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    # arch's conf_int(method="percentile"): the same percentiles, computed the same way.
    alpha = (1.0 - size) / 2
    low, high = np.percentile(results, [100 * alpha, 100 * (1.0 - alpha)], axis=0)
    return low, high


def _standard_error(results: np.ndarray) -> np.ndarray:
    """The replications' standard deviation (n - 1 denominator); NaN from a single replication."""
    if results.shape[0] < 2:
        return np.full(results.shape[1:], np.nan)
    return np.std(results, axis=0, ddof=1)


def _block_reps(values_per_rep: int, reps: int) -> int:
    return max(1, min(reps, _BLOCK_VALUES // max(values_per_rep, 1)))


def _check_reps(reps: int) -> None:
    if not isinstance(reps, int) or reps < 1:
        raise StatsError(f"bootstrap reps must be a positive integer, got {reps!r}")


def interval_estimate(
    scores: np.ndarray, statistic: Statistic, reps: int, seed: int, size: float = CI_SIZE
) -> Estimate:
    """Point estimate and stratified-bootstrap percentile CI of `statistic` on [runs, tasks, ...] scores.

    On complete data equals `rliable.library.get_interval_estimates({k: scores}, f, reps=reps)` after
    `np.random.seed(seed)`, where f is the unbatched form of `statistic`."""
    _check_reps(reps)
    scores = _check_scores(scores, "interval estimate")
    resampler = _Resampler(scores)
    rng = np.random.RandomState(seed)
    point = statistic(resampler.scores[None])[0]
    results = np.empty((reps, *point.shape))
    step = _block_reps(scores.size, reps)
    for start in range(0, reps, step):
        stop = min(reps, start + step)
        results[start:stop] = statistic(resampler.draw(rng, stop - start))
    low, high = _percentile_interval(results, size)
    return Estimate(point, low, high, reps, _standard_error(results))


def paired_interval_estimate(
    x: np.ndarray, y: np.ndarray, statistic: PairStatistic, reps: int, seed: int, size: float = CI_SIZE
) -> Estimate:
    """Like `interval_estimate` for a statistic of two independently resampled score arrays (rliable's
    StratifiedIndependentBootstrap: probability of improvement, or a `difference` of aggregates)."""
    _check_reps(reps)
    x = _check_scores(x, "probability of improvement")
    y = _check_scores(y, "probability of improvement")
    if x.shape[1:] != y.shape[1:]:
        raise StatsError(f"probability of improvement: task shapes differ, {x.shape[1:]} vs {y.shape[1:]}")
    rx, ry = _Resampler(x), _Resampler(y)
    rng = np.random.RandomState(seed)
    point = statistic(rx.scores[None], ry.scores[None])[0]
    results = np.empty((reps, *point.shape))
    # rliable draws x's indices then y's for each replication, so draws interleave one rep at a time.
    # Complete arrays of one shape draw both in one call of shape [B, 2, runs, ...]: the same stream, in
    # the same order, without a Python loop per replication.
    together = rx.complete and ry.complete and x.shape == y.shape
    step = _block_reps(x.size + y.size, reps)
    for start in range(0, reps, step):
        stop = min(reps, start + step)
        if together:
            index = rng.choice(rx.n_runs, (stop - start, 2, *x.shape), replace=True)
            bx, by = rx.scores[(index[:, 0], *rx.strata)], ry.scores[(index[:, 1], *ry.strata)]
        else:
            pairs = [(rx.draw(rng, 1)[0], ry.draw(rng, 1)[0]) for _ in range(stop - start)]
            bx, by = np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
        results[start:stop] = statistic(bx, by)
    low, high = _percentile_interval(results, size)
    return Estimate(point, low, high, reps, _standard_error(results))
