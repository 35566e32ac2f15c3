"""Gaps the report says: a resumed log with iterations missing, and a run whose last evaluation is not
finite, are warnings naming the run (with the final-score rule)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from synthetic_sweeps import STEPS_PER_ITERATION, write_run

from harness.report import curves
from harness.report.build import ReportOptions, build_report
from harness.report.runs import load_sweeps
from harness.runlog import McapSink
from harness.runstate import LOG_FILE
from madpo import metrics
from madpo.sink import TOPIC_EPISODE, TOPIC_EVAL, TOPIC_ITERATION


def resume(cell: Path, start: int, stop: int, eval_return: float | None = None) -> None:
    """Go on with the cell's log from iteration `start` to `stop` (exclusive), as a resumed run does;
    an evaluation after the last iteration, with `eval_return` when given."""
    sink = McapSink(cell / LOG_FILE)
    sink.begin(start)
    for k in range(start, stop):
        steps = (k + 1) * STEPS_PER_ITERATION
        sink.write(
            TOPIC_ITERATION,
            {
                metrics.ITERATION: k,
                metrics.ENV_STEPS: steps,
                metrics.WALL_TIME: steps / 1000.0,
                metrics.EPISODE_RETURN: 100.0 + k,
            },
        )
        sink.write(TOPIC_EPISODE, {metrics.ITERATION: k, metrics.ENV_STEPS: steps, metrics.RETURN: 100.0 + k})
        if eval_return is not None and k + 1 == stop:
            sink.write(
                TOPIC_EVAL,
                {metrics.ITERATION: k, metrics.ENV_STEPS: steps, metrics.EVAL_RETURN: eval_return},
            )
    sink.close()


def report(tmp_path: Path, metric: str = "eval") -> list[str]:
    result = build_report(
        ReportOptions(
            ["main"],
            reps=20,
            metric=metric,
            results_dir=tmp_path / "results",
            reports_dir=tmp_path / "reports",
        )
    )
    return result.warnings


def test_a_resumed_log_with_missing_iterations_is_a_warning_naming_the_run(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "main"
    # the log was cut to its first chunk (iteration 0), then the run resumed from its checkpoint at 9
    cell = write_run(sweep, "happo", "Ant-2x4", 1, 1, close=False, budget_iterations=40, eval_interval=0)
    resume(cell, 9, 40)
    for seed in (2, 3):
        write_run(sweep, "happo", "Ant-2x4", seed, 40, eval_interval=0)
    data = load_sweeps(tmp_path / "results", ["main"])
    gapped = {r.seed: r for r in data.runs}
    assert gapped[1].gaps == "8 iterations missing (1-8); resumed at iteration 9"
    assert gapped[2].gaps is None and gapped[3].gaps is None
    (warning,) = [w for w in report(tmp_path, "train") if "iterations missing" in w]
    assert warning.startswith(f"main/{cell.name} (HAPPO, Ant-2x4, seed 1): its log has 8 iterations missing")
    assert "resumed at iteration 9" in warning


def test_a_complete_resume_has_no_gap(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "main"
    cell = write_run(sweep, "happo", "Ant-2x4", 1, 9, close=False, budget_iterations=40, eval_interval=0)
    resume(cell, 9, 40)
    (run,) = load_sweeps(tmp_path / "results", ["main"]).runs
    assert run.gaps is None


def test_a_run_whose_last_evaluation_is_nan_has_no_final_score_and_a_warning(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "main"
    # evaluations after iterations 0, 5, 10; the one after the last iteration (11) came out NaN
    cell = write_run(sweep, "happo", "Ant-2x4", 1, 11, close=False, budget_iterations=12, eval_interval=5)
    resume(cell, 11, 12, eval_return=math.nan)
    for seed in (2, 3):
        write_run(sweep, "happo", "Ant-2x4", seed, 12, eval_interval=5)
    data = load_sweeps(tmp_path / "results", ["main"])
    by_seed = {c.run.seed: c for c in curves.return_curves(data).values()}
    bad = by_seed[1]
    assert bad.not_finite_at == 12 * STEPS_PER_ITERATION
    np.testing.assert_array_equal(bad.steps, np.array([1, 6, 11]) * STEPS_PER_ITERATION)
    end = 12 * STEPS_PER_ITERATION
    assert math.isnan(curves.final_score(bad, end))  # not the evaluation at iteration 10
    assert math.isfinite(curves.final_score(by_seed[2], end)) and by_seed[2].not_finite_at is None
    (warning,) = [w for w in report(tmp_path) if "finite" in w]
    assert warning.startswith(f"main/{cell.name} (HAPPO, Ant-2x4, seed 1): its last evaluation (step 48000)")
    assert "final score is its last evaluation" in warning and "left out of the final scores" in warning


def test_a_nan_evaluation_before_the_last_one_changes_nothing(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "main"
    cell = write_run(sweep, "happo", "Ant-2x4", 1, 6, close=False, budget_iterations=12, eval_interval=5)
    resume(cell, 6, 7, eval_return=math.nan)
    resume(cell, 7, 12, eval_return=500.0)
    (curve,) = curves.return_curves(load_sweeps(tmp_path / "results", ["main"])).values()
    assert curve.not_finite_at is None
    assert curves.final_score(curve, 12 * STEPS_PER_ITERATION) == 500.0
