"""The report's incentive section (harness/report/sections/incentive.py): verdicts from the measured effect,
the gradient-ratio fallback for older logs, the measured values in the table and figure, and final returns
that are the final-score section's, in the report's metric."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from synthetic_sweeps import STEPS_PER_ITERATION, write_run

from harness.report.context import ReportContext, ReportOptions
from harness.report.curves import TIDY_COLUMNS
from harness.report.runs import ReportData, load_sweeps
from harness.report.sections import incentive as section
from harness.report.sections.final_scores import final_scores
from harness.report.sections.incentive import incentive, verdict
from madpo import metrics as M

TASK = "HalfCheetah-6x1"
ITERATIONS = 10
EFFECT_EVERY = 3  # the iterations that repeat the update without the term: 0, 3, 6, 9


def _telemetry(run, effect: float | None, grad_ratio: float, outside: float) -> list[tuple]:
    """A run's incentive records as tidy rows: as the monitor logs them, or without the effect (old logs)."""
    rows = []
    for it in range(ITERATIONS):
        fields = {
            M.INCENTIVE_GRAD_RATIO: grad_ratio * (0.5 + 0.1 * it),  # median over iterations: 0.95 x
            M.OUTSIDE_BOX: outside,
        }
        if effect is None:
            fields["incentive/share"] = 0.99  # what old logs also hold: not read
        else:
            fields[M.INCENTIVE_GRAD_RATIO_MAX] = 3.0 * grad_ratio
            measured = it % EFFECT_EVERY == 0
            fields[M.INCENTIVE_EFFECT] = effect if measured else math.nan  # None in the log
            fields[M.INCENTIVE_EFFECT_KL] = 2.0 * effect if measured else math.nan
            fields[M.INCENTIVE_COEF] = 1.0
        for name, value in fields.items():
            step = (it + 1) * STEPS_PER_ITERATION
            rows.append((run.sweep, run.cell, run.algorithm, run.scenario, run.seed, run.overrides_json)
                        + ("iteration", it, step, float(it), name, value))  # fmt: skip
    return rows


def _context(
    tmp_path: Path, arms: dict[float, tuple[float | None, float, float]], metric: str = "eval"
) -> ReportContext:
    """HAPPO and one MADPO arm per sigma on TASK, two seeds each; arms: sigma -> (effect, grad ratio,
    outside-box share) of its runs."""
    results = tmp_path / "results"
    for seed in (1, 2):
        write_run(results / "map", "happo", TASK, seed, ITERATIONS)
        for sigma in arms:
            write_run(results / "map", "madpo", TASK, seed, ITERATIONS, overrides={"algo.sigma": sigma})
    data = load_sweeps(results, ["map"])
    rows = [
        row
        for run in data.runs
        if run.algorithm == "madpo"
        for row in _telemetry(run, *arms[run.overrides["algo.sigma"]])
    ]
    extra = pd.DataFrame(rows, columns=list(TIDY_COLUMNS))
    tidy = pd.concat([data.tidy, extra], ignore_index=True) if rows else data.tidy.copy()
    for column in ("sweep", "cell", "algorithm", "scenario", "overrides", "topic", "metric"):
        tidy[column] = tidy[column].astype("category")
    data = ReportData(data.runs, tidy, data.missing, data.problems)
    out = tmp_path / f"out_{metric}"
    out.mkdir()
    options = ReportOptions(["map"], reps=20, metric=metric, results_dir=results, reports_dir=tmp_path)
    return ReportContext(options, data, out)


def test_verdicts_read_the_effect_and_saturation() -> None:
    assert verdict(0.001).startswith("negligible: the term changes the update by less than 1 %")
    assert verdict(2.0).startswith("dominant: the term changes the update by 30 % or more")
    assert verdict(0.1) == "acts"
    # the thresholds: negligible below 0.01, dominant from 0.3
    assert verdict(section.NEGLIGIBLE_EFFECT) == "acts" and verdict(section.DOMINANT_EFFECT).startswith(
        "dominant"
    )
    # most samples outside the box, or a zero gradient, is saturation whatever the effect
    assert verdict(0.001, 0.5, 0.9).startswith("saturated") and verdict(0.1, 0.0).startswith("saturated")
    assert verdict(0.1, 0.5, 0.2) == "acts"
    # the effect decides, not the gradient ratio (large on one step, small on the update)
    assert verdict(0.001, 50.0, 0.0).startswith("negligible")


def test_logs_without_the_effect_get_the_gradient_ratio_rule_and_say_so() -> None:
    for ratio, word in ((1e-9, "negligible"), (3.0, "dominant"), (0.05, "acts"), (0.0, "saturated")):
        said = verdict(math.nan, ratio, 0.1)
        assert said.startswith(word) and "from the gradient ratio" in said, said
    assert verdict(math.nan, 0.05, 0.9).startswith("saturated")
    assert verdict(math.nan, math.nan) == "n/a"


def test_each_arm_shows_its_measured_values_a_verdict_and_extremes_a_warning(tmp_path: Path) -> None:
    # sigma -> (effect, gradient ratio, outside-box share)
    arms = {1000.0: (0.001, 1e-4, 0.01), 3.0: (2.0, 0.5, 0.01), 30.0: (0.1, 0.01, 0.01), 0.3: (0.2, 5.0, 0.9)}
    ctx = _context(tmp_path, arms)
    incentive(ctx)
    table = pd.read_csv(ctx.out / "incentive_strength.csv")
    # the report's arm labels, in numeric order
    assert table["arm"].tolist() == ["MADPO σ=0.3", "MADPO σ=3", "MADPO σ=30", "MADPO σ=1000"]
    table = table.set_index("arm")
    assert table.loc["MADPO σ=1000", "verdict"].startswith("negligible")
    assert table.loc["MADPO σ=3", "verdict"].startswith("dominant")
    assert table.loc["MADPO σ=30", "verdict"] == "acts"
    assert table.loc["MADPO σ=0.3", "verdict"].startswith("saturated")
    # the measured values, not only a word: medians over iterations, then over runs
    row = table.loc["MADPO σ=30"]
    assert row["effect (median)"] == pytest.approx(0.1) and row["effect KL ratio (median)"] == pytest.approx(
        0.2
    )
    assert row["grad ratio (median)"] == pytest.approx(0.01 * 0.95)
    assert row["grad ratio max (median)"] == pytest.approx(0.03)
    assert row["outside the box (median)"] == pytest.approx(0.01) and row["runs"] == 2
    assert np.isfinite(table["final return"]).all() and np.isfinite(table["HAPPO final return"]).all()
    warned = [w for w in ctx.result.warnings if "incentive" in w]
    assert len(warned) == 3 and any(
        w.startswith("MADPO σ=3 on HalfCheetah-6x1: incentive dominant") for w in warned
    )
    assert any("MADPO σ=1000" in w and "median effect 0.001" in w for w in warned)
    # the figure: one panel per scenario, a line per arm on a log axis, the two thresholds drawn
    content = ctx.result.contents["incentive_strength"]
    assert content["panels"] == [TASK]
    assert content["legend"] == ["MADPO σ=0.3", "MADPO σ=3", "MADPO σ=30", "MADPO σ=1000"]
    assert content["artists"] == [len(arms) + 2]
    assert (ctx.out / "incentive_strength.png").exists() and "Incentive strength" in ctx.sections[-1]


def test_old_logs_still_get_a_table_with_verdicts_from_the_gradient_ratio(tmp_path: Path) -> None:
    ctx = _context(tmp_path, {1000.0: (None, 1e-9, 0.01), 3.0: (None, 0.05, 0.01), 1.0: (None, 2.5, 0.8)})
    incentive(ctx)
    table = pd.read_csv(ctx.out / "incentive_strength.csv").set_index("arm")
    assert table["effect (median)"].isna().all() and table["grad ratio max (median)"].isna().all()
    assert table.loc["MADPO σ=1000", "verdict"].startswith("negligible")
    assert table.loc["MADPO σ=3", "verdict"].startswith("acts")
    assert all("from the gradient ratio" in table.loc[a, "verdict"] for a in ("MADPO σ=1000", "MADPO σ=3"))
    assert table.loc["MADPO σ=1", "verdict"].startswith("saturated")
    assert any("median gradient ratio" in w for w in ctx.result.warnings)
    assert ctx.result.contents["incentive_strength"]["panels"] == [TASK]


def test_final_returns_are_the_final_score_sections_in_the_reports_metric(tmp_path: Path) -> None:
    arms = {30.0: (0.1, 0.01, 0.01), 1000.0: (0.001, 1e-4, 0.01)}
    finals = {}
    for metric in ("eval", "train"):
        ctx = _context(tmp_path / metric, arms, metric)
        final_scores(ctx)
        incentive(ctx)
        table = pd.read_csv(ctx.out / "incentive_strength.csv").set_index("arm")
        per_task = pd.read_csv(ctx.out / "table_final_returns.csv").set_index("task").loc[TASK]
        for arm in ("MADPO σ=30", "MADPO σ=1000"):
            assert table.loc[arm, "final return"] == pytest.approx(per_task[arm], abs=1e-9)
            assert table.loc[arm, "finished runs"] == per_task[f"{arm}_n"] == 2
        assert np.allclose(table["HAPPO final return"], per_task["HAPPO"], rtol=0, atol=1e-9)
        finals[metric] = table["final return"]
    # --metric eval scores the last evaluation, --metric train the training episodes' last 10 %
    assert not np.allclose(finals["eval"], finals["train"])


def test_runs_without_the_telemetry_add_no_section(tmp_path: Path) -> None:
    ctx = _context(tmp_path, {})
    incentive(ctx)
    assert (
        ctx.sections == [] and ctx.result.warnings == [] and not (ctx.out / "incentive_strength.csv").exists()
    )


def test_the_report_writes_the_section_into_its_index(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from harness.report import build

    arms = {30.0: (0.1, 0.01, 0.01), 1000.0: (0.001, 1e-4, 0.01)}
    data = _context(tmp_path / "data", arms).data
    monkeypatch.setattr(build, "load_sweeps", lambda *_: data)
    options = ReportOptions(
        ["map"], reps=20, metric="train", results_dir=tmp_path, reports_dir=tmp_path / "r"
    )
    result = build.build_report(options)
    index = (result.directory / "index.md").read_text()
    assert "### Incentive strength" in index and "![Incentive strength](incentive_strength.png)" in index
    table = (result.directory / "incentive_strength.md").read_text()
    assert "| MADPO σ=1000 |" in table and "negligible: the term changes the update by less than 1 %" in table
    assert "Training episode return" in table  # the caption says which returns the final scores are
