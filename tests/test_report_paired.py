"""The paired section of `madpo report`: per-seed differences of the --main and baseline arms' final scores
and the study's minimum detectable effects, on synthetic runs whose final scores are set exactly."""

from __future__ import annotations

import json
from pathlib import Path
from statistics import NormalDist

import numpy as np
import pandas as pd
import pytest
import yaml

from harness.report import stats
from harness.report.build import ReportOptions, build_report
from harness.report.normalize import load_reference_scores
from harness.report.sections.paired import MDE_FACTOR, TITLE
from harness.runstate import CONFIG_FILE, LOG_FILE, STATE_FILE
from madpo import metrics
from madpo.sink import TOPIC_EVAL, TOPIC_ITERATION

STEPS = 4000  # env steps per iteration
ITERATIONS = 4
REPS = 400
TASKS = ("Ant-2x4", "HalfCheetah-6x1")


def write_scored_run(
    sweep_dir: Path,
    algo: str,
    task: str,
    seed: int,
    score: float,
    logged: int = ITERATIONS,
    cell: str | None = None,
) -> None:
    """A finished run (or, with logged < ITERATIONS, one that failed part-way) whose last evaluation is the
    normalised final score `score` exactly: an evaluation per iteration, rising linearly to it."""
    from harness.runlog import McapSink

    cell = cell or f"{algo}_{task}_s{seed}"
    cell_dir = sweep_dir / cell
    cell_dir.mkdir(parents=True, exist_ok=True)
    bounds = load_reference_scores()["scenarios"][task]
    low, high = float(bounds["random_return"]), float(bounds["reference_return"])
    config = {
        "algo": {"name": algo},
        "env": {"name": task},
        "seed": seed,
        "budget": {"name": "synthetic", "total_steps": ITERATIONS * STEPS},
    }
    config_yaml = yaml.safe_dump(config, sort_keys=True)
    (cell_dir / CONFIG_FILE).write_text(config_yaml)
    status = "done" if logged == ITERATIONS else "failed"
    state = {"cell_id": cell, "sweep": sweep_dir.name, "algo": algo, "env": task, "seed": seed}
    (cell_dir / STATE_FILE).write_text(json.dumps({**state, "overrides": {}, "status": status}))
    sink = McapSink(cell_dir / LOG_FILE)
    sink.set_metadata("config", {"yaml": config_yaml})
    sink.set_metadata("cell", {**{k: str(v) for k, v in state.items()}, "overrides": "{}"})
    sink.begin(0)
    for k in range(logged):
        steps = (k + 1) * STEPS
        value = low + (high - low) * score * (k + 1) / ITERATIONS
        sink.write(TOPIC_ITERATION, {metrics.ITERATION: k, metrics.ENV_STEPS: steps, metrics.WALL_TIME: k})
        sink.write(
            TOPIC_EVAL,
            {
                metrics.ITERATION: k,
                metrics.ENV_STEPS: steps,
                metrics.EVAL_RETURN: value,
                metrics.EVAL_EPISODES: 4,
            },
        )
    sink.close()


def write_study(
    sweep_dir: Path, spread: float, offset: float, noise: float, seeds: int = 8, tasks=TASKS, draws: int = 0
) -> None:
    """HAPPO and MADPO on `seeds` seeds: a seed's score is 0.5 + spread x z (z standard normal, the seed's
    share of both arms' draws); MADPO's is HAPPO's + offset + noise x e (e standard normal)."""
    rng = np.random.default_rng(draws)
    for task in tasks:
        for seed in range(1, seeds + 1):
            base = 0.5 + spread * rng.normal()
            write_scored_run(sweep_dir, "happo", task, seed, base)
            write_scored_run(sweep_dir, "madpo", task, seed, base + offset + noise * rng.normal())


def report(results: Path, out: Path, sweep: str, **options) -> tuple[pd.DataFrame | None, str, object]:
    result = build_report(
        ReportOptions(
            [sweep], reps=options.pop("reps", REPS), results_dir=results, reports_dir=out, **options
        )
    )
    table = result.directory / "table_paired.csv"
    frame = pd.read_csv(table) if table.exists() else None
    return frame, (result.directory / "index.md").read_text(), result


def test_a_constant_per_seed_difference_is_found_by_pairing_where_the_unpaired_iqm_is_not(
    tmp_path: Path,
) -> None:
    results = tmp_path / "results"
    write_study(results / "const", spread=0.3, offset=0.05, noise=0.0)
    table, index, result = report(results, tmp_path / "reports", "const")
    assert table is not None
    assert table["task"].tolist() == [*TASKS, "across 2 tasks"]
    assert (table["A"] == "MADPO").all() and (table["X"] == "HAPPO").all()
    assert table["pairs"].tolist() == [8, 8, 16] and (table["runs unpaired"] == 0).all()
    paired = table["mean paired difference"]
    np.testing.assert_allclose(paired, 0.05, atol=1e-9)
    # every pair differs by the constant: the interval is that constant, far from 0
    np.testing.assert_allclose(table["mean paired difference_ci_low"], 0.05, atol=1e-9)
    np.testing.assert_allclose(table["mean paired difference_ci_high"], 0.05, atol=1e-9)
    np.testing.assert_allclose(table["MDE of the paired difference"], 0.0, atol=1e-9)
    # the seeds' spread (0.3) swamps the same 0.05 when the arms' runs are resampled independently
    iqm = table.iloc[-1]
    assert iqm["IQM difference_ci_low"] < 0.0 < iqm["IQM difference_ci_high"]
    assert iqm["MDE of the IQM difference"] > 0.05
    # and the report's own aggregates, unpaired, cannot tell the arms apart either
    aggregates = pd.read_csv(result.directory / "table_aggregates.csv").set_index("algorithm")
    assert aggregates.loc["MADPO", "IQM_ci_low"] < aggregates.loc["HAPPO", "IQM_ci_high"]
    line = next(line for line in index.splitlines() if line.startswith("- MADPO − HAPPO: paired difference"))
    assert "+0.050 [+0.050, +0.050] over 16 pairs on 2 tasks;" in line
    assert f"an IQM difference of {iqm['MDE of the IQM difference']:.3f} (paired: 0.000)" in line
    assert "80% power, two-sided 5% test" in line
    assert index.index("## In brief") < index.index("## Figures and tables")
    figure = result.contents["fig_paired"]
    assert figure["panels"] == ["MADPO − HAPPO"] and all(n > 0 for n in figure["artists"])
    caption = (result.directory / "table_paired.md").read_text()
    assert "MDE = (z_0.975 + z_0.80) x SE = 2.80 x SE" in caption and "percentile bootstrap" in caption


def test_with_noise_in_the_differences_the_paired_interval_still_excludes_zero(tmp_path: Path) -> None:
    results = tmp_path / "results"
    write_study(results / "noisy", spread=0.3, offset=0.05, noise=0.01, draws=3)
    table, _, _ = report(results, tmp_path / "reports", "noisy")
    across = table.iloc[-1]
    assert 0.0 < across["mean paired difference_ci_low"] < 0.05 < across["mean paired difference_ci_high"]
    assert across["IQM difference_ci_low"] < 0.0 < across["IQM difference_ci_high"]
    assert across["MDE of the paired difference"] < 0.05 < across["MDE of the IQM difference"]


def test_unmatched_unfinished_and_doubled_seeds_are_dropped_and_counted(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "ragged"
    task = "Ant-2x4"
    for seed in (1, 2, 3, 4, 5):
        write_scored_run(sweep, "madpo", task, seed, 0.4 + 0.1 * seed, logged=2 if seed == 3 else ITERATIONS)
    for seed in (1, 2, 3, 4, 7):
        write_scored_run(sweep, "happo", task, seed, 0.3 + 0.1 * seed)
    write_scored_run(sweep, "happo", task, 2, 0.9, cell="happo_again_s2")  # which seed-2 run pairs is unclear
    table, index, _ = report(tmp_path / "results", tmp_path / "reports", "ragged")
    # pairs: seeds 1 and 4 (3: MADPO's stopped early; 5, 7: one arm only; 2: two HAPPO runs)
    row = table.iloc[0]
    assert row["task"] == task and row["pairs"] == 2 and row["runs unpaired"] == 11 - 4
    assert row["mean paired difference"] == pytest.approx(0.1)
    assert table.iloc[-1]["pairs"] == 2 and table.iloc[-1]["runs unpaired"] == 7
    assert "over 2 pairs on 1 task (7 runs unpaired);" in index


def test_a_task_with_one_pair_gets_no_interval_and_stays_out_of_the_across_task_row(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "thin"
    write_study(sweep, spread=0.1, offset=0.02, noise=0.01, seeds=4, tasks=("Ant-2x4",))
    write_scored_run(sweep, "madpo", "HalfCheetah-6x1", 1, 0.5)
    write_scored_run(sweep, "happo", "HalfCheetah-6x1", 1, 0.4)
    table, _, _ = report(tmp_path / "results", tmp_path / "reports", "thin")
    cheetah = table.set_index("task").loc["HalfCheetah-6x1"]
    assert cheetah["pairs"] == 1 and np.isnan(cheetah["mean paired difference"])
    assert np.isnan(cheetah["MDE of the paired difference"])
    across = table.iloc[-1]
    assert across["task"] == "across 1 task" and across["pairs"] == 4 and across["runs unpaired"] == 2


def test_the_detectable_effects_shrink_with_the_spread(tmp_path: Path) -> None:
    results = tmp_path / "results"
    write_study(results / "wide", spread=0.3, offset=0.05, noise=0.05, draws=1)
    write_study(results / "narrow", spread=0.05, offset=0.05, noise=0.01, draws=1)
    wide, _, _ = report(results, tmp_path / "wide", "wide")
    narrow, _, _ = report(results, tmp_path / "narrow", "narrow")
    for column in ("MDE of the IQM difference", "MDE of the paired difference"):
        assert (narrow[column] < wide[column]).all(), column
    # the same draws scaled: the spread is 6x (IQM) and 5x (paired) smaller, so are the MDEs, roughly
    assert narrow.iloc[-1]["MDE of the IQM difference"] < wide.iloc[-1]["MDE of the IQM difference"] / 3


def test_the_mde_formula_is_a_hand_computation_on_a_small_case(tmp_path: Path) -> None:
    normal = NormalDist()
    assert (
        MDE_FACTOR
        == pytest.approx(normal.inv_cdf(0.975) + normal.inv_cdf(0.8))
        == pytest.approx(2.8016, abs=1e-4)
    )
    assert float(stats.minimum_detectable_effect(0.1)) == pytest.approx(0.28016, abs=1e-5)
    # one task, three seeds
    madpo, happo = np.array([0.2, 0.5, 0.9]), np.array([0.1, 0.5, 0.6])
    sweep = tmp_path / "results" / "small"
    for seed, (a, x) in enumerate(zip(madpo, happo, strict=True), start=1):
        write_scored_run(sweep, "madpo", "Ant-2x4", seed, a)
        write_scored_run(sweep, "happo", "Ant-2x4", seed, x)
    reps, seed = 4000, 7
    table, _, _ = report(tmp_path / "results", tmp_path / "reports", "small", reps=reps, seed=seed)
    row = table.iloc[0]
    # the report's bootstrap by hand: rliable's stream, one RandomState(seed) per estimate
    rs = np.random.RandomState(seed)
    diffs = madpo - happo
    means = np.array([diffs[rs.choice(3, (3, 1))].mean() for _ in range(reps)])
    assert row["MDE of the paired difference"] == pytest.approx(2.80158 * means.std(ddof=1), rel=1e-4)
    # ... which is about the plug-in standard error of a mean of three, sqrt(mean((d - d.mean())^2) / 3)
    plug_in = np.sqrt(np.mean((diffs - diffs.mean()) ** 2) / 3)
    assert row["MDE of the paired difference"] == pytest.approx(MDE_FACTOR * plug_in, rel=0.05)
    rs = np.random.RandomState(seed)
    iqm_diffs = []
    for _ in range(reps):
        a = madpo[rs.choice(3, (3, 1))].ravel()
        x = happo[rs.choice(3, (3, 1))].ravel()
        iqm_diffs.append(a.mean() - x.mean())  # the IQM of three values trims none (int(0.75) = 0)
    assert row["MDE of the IQM difference"] == pytest.approx(2.80158 * np.std(iqm_diffs, ddof=1), rel=1e-4)
    assert row["IQM difference"] == pytest.approx(madpo.mean() - happo.mean())


def test_without_pairs_the_section_is_a_one_line_note(tmp_path: Path) -> None:
    results = tmp_path / "results"
    for seed in (1, 2):
        write_scored_run(results / "apart", "madpo", "Ant-2x4", seed, 0.5)
        write_scored_run(results / "apart", "happo", "Ant-2x4", seed + 2, 0.4)
        write_scored_run(results / "alone", "madpo", "Ant-2x4", seed, 0.5)
    cases = (
        ("apart", {}, "MADPO − HAPPO: no seed has finished runs of both arms"),
        ("alone", {}, "no --main arm with a baseline arm to compare"),
        ("apart", {"main": ["hatrpo"]}, "no --main arm with a baseline arm to compare"),
    )
    for i, (sweep, options, why) in enumerate(cases):
        table, index, result = report(results, tmp_path / f"r{i}", sweep, **options)
        assert table is None and "fig_paired" not in result.contents
        note = index.split(f"### {TITLE}\n\n", 1)[1].split("\n", 1)[0]
        assert note.startswith("Skipped: ") and why in note, note


def test_a_reference_curve_from_another_code_base_is_not_paired(tmp_path: Path) -> None:
    results = tmp_path / "results"
    write_study(results / "val", spread=0.1, offset=0.05, noise=0.01, seeds=3, tasks=("Ant-2x4",))
    end = ITERATIONS * STEPS
    rows = [
        {
            "scenario": "Ant-2x4",
            "seed": seed,
            "env_steps": step,
            "train_return": 1.0,
            "eval_return": 100.0 * seed,
        }
        for seed in (1, 2, 3)
        for step in (0, end // 2, end)
    ]
    reference = tmp_path / "harl.csv"
    pd.DataFrame(rows).to_csv(reference, index=False)
    table, index, _ = report(results, tmp_path / "reports", "val", references=[("HARL HAPPO", reference)])
    assert sorted(set(zip(table["A"], table["X"], strict=True))) == [("MADPO", "HAPPO")]
    assert "- MADPO − HARL HAPPO: not paired; HARL HAPPO is a reference curve" in index
