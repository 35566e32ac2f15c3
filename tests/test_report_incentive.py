"""The report's incentive-strength section: one line per arm, verdicts, and warnings at both extremes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from harness.report.incentive import arm_label, incentive_section, verdict
from harness.report.load import TIDY_COLUMNS, ReportData, RunRecord
from madpo import metrics as M


def run(cell: str, sigma: float) -> RunRecord:
    return RunRecord(
        sweep="map",
        cell=cell,
        cell_dir=Path(cell),
        algorithm="madpo",
        scenario="HalfCheetah-6x1",
        seed=1,
        overrides={"algo.sigma": sigma},
        status="done",
        has_log=True,
        log_complete=True,
        problem=None,
    )


def tidy(runs: dict[str, float]) -> pd.DataFrame:
    rows = []
    for cell, ratio in runs.items():
        for it in range(10):
            for metric, value in ((M.INCENTIVE_GRAD_RATIO, ratio * (1 + 0.1 * it)), (M.INCENTIVE_SHARE, 0.1)):
                rows.append(
                    (
                        "map",
                        cell,
                        "madpo",
                        "HalfCheetah-6x1",
                        1,
                        "{}",
                        "iteration",
                        it,
                        4000 * (it + 1),
                        float(it),
                        metric,
                        value,
                    )
                )
    return pd.DataFrame(rows, columns=list(TIDY_COLUMNS))


def test_each_arm_gets_a_line_a_verdict_and_extremes_a_warning() -> None:
    ratios = {"b": 1e-9, "a": 3.0, "c": 0.05}
    sigmas = {"a": 3.0, "b": 1000.0, "c": 10.0}
    episodes = pd.DataFrame(
        [
            (
                "map",
                "a",
                "madpo",
                "HalfCheetah-6x1",
                1,
                "{}",
                "episode",
                it,
                4000 * (it + 1),
                0.0,
                "episode/return",
                it,
            )
            for it in range(10)
        ],
        columns=list(TIDY_COLUMNS),
    )
    frame = pd.concat([tidy(ratios), episodes], ignore_index=True)
    data = ReportData(runs=[run(c, sigmas[c]) for c in ratios], tidy=frame, missing=[], problems=[])
    figures, saved, warnings = [], [], []
    incentive_section(data, lambda fig, *rest: figures.append(fig), saved.append, warnings.append)
    assert len(figures) == 1
    lines = figures[0].axes[0].get_lines()
    labels = {line.get_label() for line in lines if not line.get_label().startswith("_")}
    assert labels == {"MADPO sigma=3", "MADPO sigma=10", "MADPO sigma=1000"}
    assert list(saved[0].frame["arm"]) == ["MADPO sigma=3", "MADPO sigma=10", "MADPO sigma=1000"]
    table = saved[0].frame.set_index("arm")
    assert table.loc["MADPO sigma=3", "verdict"].startswith("dominant")
    assert table.loc["MADPO sigma=1000", "verdict"].startswith("negligible: MADPO equals HAPPO")
    assert table.loc["MADPO sigma=10", "verdict"] == "acts"
    # final return: the mean over the run's last 10 % of steps (36000 and 40000: returns 8 and 9)
    assert table.loc["MADPO sigma=3", "final return (median)"] == 8.5
    assert np.isnan(table.loc["MADPO sigma=10", "final return (median)"])
    assert np.isclose(table.loc["MADPO sigma=10", "grad ratio (median)"], 0.05 * 1.45)
    assert len(warnings) == 2 and any("sigma=3 on" in w and "dominant" in w for w in warnings)


def test_verdict_thresholds_and_labels() -> None:
    assert verdict(M.NEGLIGIBLE_GRAD_RATIO / 2).startswith("negligible")
    assert verdict(M.DOMINANT_GRAD_RATIO * 2).startswith("dominant")
    assert verdict(0.5) == "acts" and verdict(float("nan")) == "n/a"
    # a zero gradient, or most samples outside the action box, is saturation, not a negligible incentive
    assert verdict(0.0).startswith("saturated") and verdict(1e-9, 0.8).startswith("saturated")
    assert verdict(1e-9, 0.1).startswith("negligible") and verdict(0.5, 0.2) == "acts"
    assert arm_label(run("x", 0.3)) == "MADPO sigma=0.3"


def test_runs_without_the_metric_add_no_section() -> None:
    data = ReportData(
        runs=[run("a", 1.0)], tidy=pd.DataFrame(columns=list(TIDY_COLUMNS)), missing=[], problems=[]
    )
    called = []
    incentive_section(data, lambda *a: called.append(a), called.append, called.append)
    assert called == []
