"""The report's bootstrap equals rliable's on fixed data and seeds, and handles ragged runs."""

from __future__ import annotations

import numpy as np
import pytest
from rliable import library as rly
from rliable import metrics as rm

from harness.report import stats

SEED = 11


def _four(x: np.ndarray) -> np.ndarray:
    return np.array(
        [rm.aggregate_median(x), rm.aggregate_iqm(x), rm.aggregate_mean(x), rm.aggregate_optimality_gap(x)]
    )


@pytest.fixture
def scores() -> np.ndarray:
    return np.random.default_rng(5).normal(0.6, 0.3, size=(5, 7))


def _rliable(score_dict, func, reps, **kw):
    np.random.seed(SEED)  # rliable's StratifiedBootstrap draws from numpy's global generator
    return rly.get_interval_estimates(score_dict, func, reps=reps, **kw)


def test_aggregates_equal_rliable(scores: np.ndarray) -> None:
    point, interval = _rliable({"a": scores}, _four, reps=3000)
    est = stats.interval_estimate(scores, stats.aggregates, 3000, SEED)
    np.testing.assert_allclose(est.point, point["a"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(est.low, interval["a"][0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(est.high, interval["a"][1], rtol=0, atol=1e-12)
    assert est.low[1] < est.point[1] < est.high[1]


def test_iqm_curve_equals_rliable() -> None:
    curves = np.random.default_rng(6).normal(size=(4, 3, 12))

    def per_step(x: np.ndarray) -> np.ndarray:
        return np.array([rm.aggregate_iqm(x[..., k]) for k in range(x.shape[-1])])

    point, interval = _rliable({"a": curves}, per_step, reps=400)
    est = stats.interval_estimate(curves, stats.iqm, 400, SEED)
    np.testing.assert_allclose(est.point, point["a"], atol=1e-12)
    np.testing.assert_allclose(np.stack([est.low, est.high]), interval["a"], atol=1e-12)


def test_probability_of_improvement_equals_rliable(scores: np.ndarray) -> None:
    other = np.random.default_rng(7).normal(0.5, 0.3, size=(4, 7))  # unequal run counts
    point, interval = _rliable({"x,y": [scores, other]}, rm.probability_of_improvement, reps=500)
    est = stats.paired_interval_estimate(scores, other, stats.probability_of_improvement, 500, SEED)
    np.testing.assert_allclose(est.point, point["x,y"], atol=1e-12)
    np.testing.assert_allclose([est.low[0], est.high[0]], interval["x,y"].ravel(), atol=1e-12)


def test_equal_run_counts_draw_both_arms_at_once_and_still_equal_rliable(scores: np.ndarray) -> None:
    other = np.random.default_rng(8).normal(0.5, 0.3, size=scores.shape)
    point, interval = _rliable({"x,y": [scores, other]}, rm.probability_of_improvement, reps=500)
    est = stats.paired_interval_estimate(scores, other, stats.probability_of_improvement, 500, SEED)
    np.testing.assert_allclose(est.point, point["x,y"], atol=1e-12)
    np.testing.assert_allclose([est.low[0], est.high[0]], interval["x,y"].ravel(), atol=1e-12)

    def iqm_difference(x: np.ndarray, y: np.ndarray) -> float:
        return rm.aggregate_iqm(x) - rm.aggregate_iqm(y)

    point, interval = _rliable({"x,y": [scores, other]}, iqm_difference, reps=500)
    est = stats.paired_interval_estimate(scores, other, stats.difference(stats.iqm), 500, SEED)
    assert est.point == pytest.approx(point["x,y"], abs=1e-12)
    np.testing.assert_allclose([est.low, est.high], interval["x,y"].ravel(), atol=1e-12)


def test_standard_error_is_the_spread_of_the_replications(scores: np.ndarray) -> None:
    est = stats.interval_estimate(scores, stats.mean, 300, SEED)
    rs = np.random.RandomState(SEED)  # the report's stream, replayed
    columns = np.arange(scores.shape[1])
    means = [np.mean(scores[rs.choice(scores.shape[0], scores.shape), columns]) for _ in range(300)]
    assert est.se == pytest.approx(np.std(means, ddof=1), rel=1e-12)
    assert np.isnan(stats.interval_estimate(scores, stats.mean, 1, SEED).se)
    # a z test at 5 % (two-sided) with 80 % power detects 2.80 standard errors
    assert float(stats.minimum_detectable_effect(est.se)) == pytest.approx(2.8016 * est.se, rel=1e-4)


def test_performance_profile_equals_rliable(scores: np.ndarray) -> None:
    taus = np.linspace(0.0, 1.2, 13)
    np.random.seed(SEED)
    point, interval = rly.create_performance_profile({"a": scores}, taus, reps=300)
    est = stats.interval_estimate(scores, stats.score_distribution(taus), 300, SEED)
    np.testing.assert_allclose(est.point, point["a"], atol=1e-12)
    np.testing.assert_allclose(np.stack([est.low, est.high]), interval["a"], atol=1e-12)


def test_seeded_and_independent_of_other_estimates(scores: np.ndarray) -> None:
    first = stats.interval_estimate(scores, stats.iqm, 500, 3)
    stats.interval_estimate(scores * 2, stats.iqm, 500, 3)
    again = stats.interval_estimate(scores, stats.iqm, 500, 3)
    other_seed = stats.interval_estimate(scores, stats.iqm, 500, 4)
    assert first.low == again.low and first.high == again.high
    assert (first.low, first.high) != (other_seed.low, other_seed.high)


def test_ragged_columns_resample_only_available_runs() -> None:
    scores = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, np.nan]])
    est = stats.interval_estimate(scores, stats.mean, 2000, 0)
    # Task means: 2 (three runs) and 15 (two runs); a missing run must never count as a value.
    assert est.point == pytest.approx((2.0 + 15.0) / 2)
    assert 2 * est.low >= 1.0 + 10.0 and 2 * est.high <= 3.0 + 20.0
    iqm_point = stats.interval_estimate(scores, stats.iqm, 10, 0).point
    assert iqm_point == pytest.approx(np.mean([2.0, 3.0, 10.0]))  # 5 values: trim int(1.25) = 1 each side


def test_missing_step_points_shrink_the_sample() -> None:
    curves = np.random.default_rng(1).normal(size=(5, 2, 6))
    curves[3:, 1, 4:] = np.nan  # two runs of task 1 stop early
    est = stats.interval_estimate(curves, stats.iqm, 300, 0)
    assert np.isfinite(est.point).all() and np.isfinite(est.low).all()
    from scipy.stats import trim_mean

    available = np.concatenate([curves[:, 0, 5], curves[:3, 1, 5]])  # the 8 runs that reach step 5
    assert est.point[5] == pytest.approx(trim_mean(available, 0.25))
    assert est.point[:4] == pytest.approx(stats.interval_estimate(curves[:, :, :4], stats.iqm, 10, 0).point)


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros(3), "must be \\[runs, tasks"),
        (np.zeros((0, 2)), "no runs"),
        (np.array([[np.inf, 1.0]]), "infinite"),
    ],
)
def test_bad_scores_raise_one_line(bad: np.ndarray, message: str) -> None:
    with pytest.raises(stats.StatsError, match=message):
        stats.interval_estimate(bad, stats.iqm, 10, 0)
    with pytest.raises(stats.StatsError, match="positive integer"):
        stats.interval_estimate(np.ones((2, 2)), stats.iqm, 0, 0)
