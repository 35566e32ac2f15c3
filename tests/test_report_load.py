"""Reading sweeps into the tidy table; grid alignment, normalisation, damaged logs, missing cells."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from synthetic_sweeps import STEPS_PER_ITERATION, write_run

from harness.report import curves, normalize
from harness.report import runs as discovery
from harness.report.curves import Curve
from harness.report.runs import ReportDataError, RunRecord, load_sweeps


def _run(cell: str = "c") -> RunRecord:
    return RunRecord("s", cell, Path(cell), "happo", "Ant-2x4", 1, {}, "done", True, True, None)


def test_tidy_table_has_every_record_and_identity(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "main"
    write_run(sweep, "madpo", "Ant-2x4", 1, 12, overrides={"algo.lam": 0.2})
    write_run(sweep, "happo", "Ant-2x4", 2, 9)
    data = load_sweeps(tmp_path / "results", ["main"])
    tidy = data.tidy
    assert tuple(tidy.columns) == curves.TIDY_COLUMNS
    returns = tidy[tidy["metric"] == curves.RETURN_METRIC]
    assert returns.groupby("algorithm", observed=True).size().to_dict() == {"happo": 9, "madpo": 12}
    madpo = returns[returns["algorithm"] == "madpo"]
    assert set(madpo["overrides"]) == {json.dumps({"algo.lam": 0.2})}
    assert madpo["seed"].unique().tolist() == [1]
    assert madpo["step"].max() == 12 * STEPS_PER_ITERATION
    assert madpo["wall_time"].notna().all()  # episode rows take their iteration's wall time
    assert not data.missing and not data.problems
    runs = {r.algorithm: r for r in data.runs}
    assert runs["madpo"].params["algo.lam"] == 0.2 and runs["madpo"].variant_overrides == {"algo.lam": 0.2}
    assert runs["happo"].log_complete


def test_align_interpolates_inside_each_run_and_never_extrapolates() -> None:
    short = Curve(_run("a"), np.array([0.0, 10.0, 20.0]), np.array([0.0, 10.0, 40.0]), 20.0)
    late = Curve(_run("b"), np.array([10.0, 40.0]), np.array([1.0, 4.0]), 40.0)
    grid = curves.step_grid([short, late], 5)
    np.testing.assert_allclose(grid, [0, 10, 20, 30, 40])
    aligned = curves.align([short, late], grid)
    np.testing.assert_allclose(aligned[0, :3], [0, 10, 40])
    assert np.isnan(aligned[0, 3:]).all()  # the short run ends at 20
    assert np.isnan(aligned[1, 0]) and aligned[1, 2] == pytest.approx(2.0)
    assert np.sum(~np.isnan(aligned), axis=0).tolist() == [1, 2, 2, 1, 1]  # runs reaching each point


def test_a_run_keeps_its_last_episode_return_up_to_its_last_logged_step() -> None:
    # Walker2d: the last training episode ended at 30, the run logged iterations up to 40 (the end)
    finished = Curve(_run("a"), np.array([0.0, 10.0, 30.0]), np.array([0.0, 10.0, 30.0]), 40.0)
    stopped = Curve(_run("b"), np.array([0.0, 10.0]), np.array([1.0, 2.0]), 20.0)
    grid = np.array([0.0, 10.0, 20.0, 30.0, 40.0, 50.0])
    aligned = curves.align([finished, stopped], grid)
    np.testing.assert_allclose(aligned[0, :5], [0, 10, 20, 30, 30])
    assert np.isnan(aligned[0, 5])  # beyond what the run logged
    np.testing.assert_allclose(aligned[1, :3], [1, 2, 2])
    assert np.isnan(aligned[1, 3:]).all()


def test_final_score_needs_the_end_and_averages_the_last_tenth() -> None:
    steps = np.arange(1, 101) * 100.0
    done = Curve(_run(), steps, np.arange(100.0), 10_000.0)
    assert curves.final_score(done, 10_000.0, 0.1) == pytest.approx(np.mean(np.arange(89.0, 100.0)))
    stopped = Curve(_run(), steps[:60], np.arange(60.0), 6_000.0)
    assert np.isnan(curves.final_score(stopped, 10_000.0, 0.1))
    # Episodes end rarely: a run that logged up to the end but whose last episode ended earlier is finished,
    # and scores its latest episodes.
    sparse = Curve(_run(), steps[:60], np.arange(60.0), 10_000.0)
    assert curves.final_score(sparse, 10_000.0, 0.1) == 59.0


def test_reference_normalisation_uses_the_versioned_file(tmp_path: Path) -> None:
    scores = normalize.load_reference_scores()
    ant = scores["scenarios"]["Ant-2x4"]
    norm = normalize.reference_normalizer(["Ant-2x4"])
    np.testing.assert_allclose(norm("Ant-2x4", [ant["random_return"], ant["reference_return"]]), [0.0, 1.0])
    assert "reference_scores.json v" in norm.label
    for entry in scores["scenarios"].values():  # every number says where it came from
        assert isinstance(entry["random_return"], float) and entry["reference_source"]
    with pytest.raises(
        normalize.NormalizationError, match="no reference scores for scenario 'Nope-1x1'.*minmax"
    ):
        normalize.reference_normalizer(["Nope-1x1"])
    bad = tmp_path / "bad.json"
    bad.write_text('{"scenarios": {"Ant-2x4": {"random_return": 5, "reference_return": 1}}}')
    with pytest.raises(normalize.NormalizationError, match="must exceed"):
        normalize.reference_normalizer(["Ant-2x4"], bad)


def test_a_users_reference_file_is_read_on_top_of_the_packages(tmp_path: Path) -> None:
    own = tmp_path / "own.json"
    own.write_text(
        '{"scenarios": {"Mine-2x1": {"random_return": -10, "reference_return": 90},'
        ' "Ant-2x4": {"random_return": 0, "reference_return": 2000}}}'
    )
    norm = normalize.reference_normalizer(["Mine-2x1", "Ant-2x4", "HalfCheetah-6x1"], extra=own)
    np.testing.assert_allclose(norm("Mine-2x1", [-10.0, 40.0]), [0.0, 0.5])
    np.testing.assert_allclose(norm("Ant-2x4", [1000.0]), [0.5])  # the user's entry replaces the package's
    cheetah = normalize.load_reference_scores()["scenarios"]["HalfCheetah-6x1"]
    np.testing.assert_allclose(norm("HalfCheetah-6x1", [cheetah["random_return"]]), [0.0])
    assert norm.label.endswith(f"reference_scores.json v1, and {own})")
    with pytest.raises(normalize.NormalizationError, match=r"'Nope-1x1' in .*reference_scores.json or .*own"):
        normalize.reference_normalizer(["Nope-1x1"], extra=own)
    own.write_text('{"scenarios": {"Mine-2x1": {"random_return": -10}}}')
    with pytest.raises(normalize.NormalizationError, match=r"own.json: scenario 'Mine-2x1' needs numeric"):
        normalize.reference_normalizer(["Mine-2x1"], extra=own)


def test_minmax_normalisation_is_labelled_and_spans_the_data() -> None:
    norm = normalize.minmax_normalizer({"Ant-2x4": np.array([-5.0, 5.0, np.nan, 15.0])})
    np.testing.assert_allclose(norm("Ant-2x4", [-5.0, 5.0, 15.0]), [0.0, 0.5, 1.0])
    assert "min-max" in norm.label and "min-max" in norm.short_label


def test_truncated_log_gives_its_complete_part(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "main"
    cell = write_run(sweep, "happo", "Ant-2x4", 1, 100, close=False, status="running", flush_every=10)
    log = cell / "run.mcap"
    log.write_bytes(log.read_bytes()[: int(log.stat().st_size * 0.7)])  # a writer killed mid-file
    data = load_sweeps(tmp_path / "results", [])
    (run,) = data.runs
    assert not run.log_complete and run.problem
    assert len(data.problems) == 1 and "recovered" in data.problems[0]
    curve = curves.return_curves(data, "train")[run.key]
    assert 0 < len(curve.steps) < 100
    np.testing.assert_array_equal(curve.steps, np.arange(1, len(curve.steps) + 1) * STEPS_PER_ITERATION)
    assert any("status running; its partial log is used" in line for line in data.missing)


def test_missing_cells_are_listed(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "main"
    write_run(sweep, "happo", "Ant-2x4", 1, 5)
    pending = sweep / "pending_cell"
    pending.mkdir()
    (pending / "state.json").write_text(
        json.dumps(
            {"cell_id": "pending_cell", "algo": "madpo", "env": "Ant-2x4", "seed": 3, "status": "pending"}
        )
    )
    data = load_sweeps(tmp_path / "results", ["main"])
    assert len(data.runs) == 2
    assert data.missing == ["main/pending_cell (madpo, Ant-2x4, seed 3): status pending, no log"]


@pytest.mark.parametrize(
    "state, message",
    [("{not json", "not readable JSON"), ('{"status": "done"}', "cannot tell the run's algorithm")],
)
def test_bad_state_is_one_line_error(tmp_path: Path, state: str, message: str) -> None:
    cell = tmp_path / "results" / "main" / "cell"
    cell.mkdir(parents=True)
    (cell / "state.json").write_text(state)
    with pytest.raises(ReportDataError, match=message):
        load_sweeps(tmp_path / "results", ["main"])


def test_unknown_sweep_names_the_known_ones(tmp_path: Path) -> None:
    (tmp_path / "results" / "smoke").mkdir(parents=True)
    with pytest.raises(ReportDataError, match="sweep 'nope' not found.*smoke"):
        load_sweeps(tmp_path / "results", ["nope"])


def test_cells_of_the_sweep_grid_that_never_started_are_missing(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "main"
    done = write_run(sweep, "happo", "Ant-2x4", 1, 5)
    (sweep / "grid.json").write_text(json.dumps({"cells": [done.name, "madpo_Ant-2x4_s1_abc"]}))
    stale = write_run(sweep, "happo", "Ant-2x4", 2, 5)  # from an earlier expansion of the sweep
    data = load_sweeps(tmp_path / "results", ["main"])
    assert data.missing == ["main/madpo_Ant-2x4_s1_abc: in the sweep's grid, never started"]
    assert [r.cell for r in data.runs] == [done.name]
    assert data.left_out == [
        "main: 1 cells on disk are not in the sweep's last expansion (grid.json) and are left out: "
        f"{stale.name}"
    ]


def test_a_slice_lists_only_its_own_stale_cells(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "main"
    done = write_run(sweep, "happo", "Ant-2x4", 1, 5)
    (sweep / "grid.json").write_text(json.dumps({"cells": [done.name]}))
    write_run(sweep, "happo", "Ant-2x4", 2, 5)  # stale, outside the slice seed=1
    stale_in_slice = write_run(sweep, "madpo", "Ant-2x4", 1, 5)
    data = load_sweeps(tmp_path / "results", ["main"], only=["seed=1"])
    assert [r.cell for r in data.runs] == [done.name]
    assert data.left_out == [
        "main: 1 cells on disk are not in the sweep's last expansion (grid.json) and are left out: "
        f"{stale_in_slice.name}"
    ]
    with pytest.raises(ReportDataError, match="unknown key 'colour'"):
        load_sweeps(tmp_path / "results", ["main"], only=["colour=red"])


def test_a_stale_cell_without_a_readable_state_is_placed_by_its_id(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "main"
    done = write_run(sweep, "happo", "Ant-2x4", 1, 5)
    (sweep / "grid.json").write_text(json.dumps({"cells": [done.name]}))
    for seed in (1, 2):  # stale cells whose state.json is damaged: their names are cell ids
        stale = write_run(sweep, "madpo", "Ant-2x4", seed, 5)
        (stale / "state.json").write_text("{damaged")
        stale.rename(sweep / f"madpo_Ant-2x4_s{seed}_abc{seed}")
    data = load_sweeps(tmp_path / "results", ["main"], only=["seed=1"])
    assert [r.cell for r in data.runs] == [done.name]
    assert data.left_out == [
        "main: 1 cells on disk are not in the sweep's last expansion (grid.json) and are left out: "
        "madpo_Ant-2x4_s1_abc1"
    ]
    assert load_sweeps(tmp_path / "results", ["main"], only=["algo=happo"]).left_out == []


def test_a_cell_in_two_sweeps_counts_once(tmp_path: Path) -> None:
    for sweep in ("a", "b"):
        write_run(tmp_path / "results" / sweep, "happo", "Ant-2x4", 1, 5)
    data = load_sweeps(tmp_path / "results", [])
    assert [r.key for r in data.runs] == ["a/happo_Ant-2x4_s1"]
    assert data.left_out == ["b/happo_Ant-2x4_s1: the same cell as a/happo_Ant-2x4_s1; counted once"]
    assert data.tidy["sweep"].unique().tolist() == ["a"]


def test_sweep_wide_overrides_are_not_variants(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "smoke"
    write_run(sweep, "happo", "Ant-2x4", 1, 5, overrides={"train.n_envs": 4})
    write_run(sweep, "madpo", "Ant-2x4", 1, 5, overrides={"train.n_envs": 4, "algo.lam": 0.2})
    runs = {r.algorithm: r for r in load_sweeps(tmp_path / "results", []).runs}
    assert runs["happo"].variant_overrides == {}
    assert runs["madpo"].variant_overrides == {"algo.lam": 0.2}


def test_parallel_reading_gives_the_same_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for seed in (1, 2, 3, 4):
        write_run(tmp_path / "results" / "main", "happo", "Ant-2x4", seed, 6)
    serial = load_sweeps(tmp_path / "results", [])
    monkeypatch.setattr(discovery, "PARALLEL_MIN_CELLS", 1)
    monkeypatch.setattr(discovery.os, "cpu_count", lambda: 2)
    parallel = load_sweeps(tmp_path / "results", [])
    assert [r.key for r in parallel.runs] == [r.key for r in serial.runs]
    pd.testing.assert_frame_equal(parallel.tidy, serial.tidy)


def test_evaluation_curves_are_the_eval_records_and_a_final_score_is_the_last_one(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "main"
    write_run(sweep, "happo", "Ant-2x4", 1, 12, eval_interval=5)
    data = load_sweeps(tmp_path / "results", [])
    (run,) = data.runs
    evaluation, training = curves.return_curves(data)[run.key], curves.return_curves(data, "train")[run.key]
    assert evaluation.metric == "eval" and training.metric == "train"
    # evaluations after iterations 0, 5, 10 and the last (11); training episodes after every iteration
    np.testing.assert_array_equal(evaluation.steps, np.array([1, 6, 11, 12]) * STEPS_PER_ITERATION)
    assert len(training.steps) == 12
    end = 12 * STEPS_PER_ITERATION
    assert curves.final_score(evaluation, end, 0.5) == evaluation.values[-1]
    # the training episodes from step 24000 on
    assert curves.final_score(training, end, 0.5) == pytest.approx(training.values[5:].mean())
    with pytest.raises(ValueError, match="metric must be one of eval, train"):
        curves.return_curves(data, "test")


def test_a_run_without_evaluations_has_no_eval_curve(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "main"
    write_run(sweep, "happo", "Ant-2x4", 1, 6, eval_interval=0)
    data = load_sweeps(tmp_path / "results", [])
    assert curves.return_curves(data) == {}
    assert len(curves.return_curves(data, "train")) == 1


def test_only_reads_the_slice_and_lists_no_other_cell(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "study"
    for scenario in ("Ant-2x4", "Walker2d-6x1"):
        for seed in (1, 2):
            write_run(sweep, "happo", scenario, seed, 9)
            write_run(sweep, "madpo", scenario, seed, 9)
    unfinished = write_run(sweep, "happo", "HalfCheetah-6x1", 1, 3, status="running", close=False)
    state = json.loads((unfinished / "state.json").read_text())
    (unfinished / "state.json").write_text(json.dumps({**state, "grid": "happo"}))
    whole = load_sweeps(tmp_path / "results", ["study"])
    assert len(whole.runs) == 9 and len(whole.missing) == 1  # the running cell's partial log
    data = load_sweeps(tmp_path / "results", ["study"], ["env=Ant-2x4,Walker2d-6x1", "seed=2"])
    assert sorted((r.algorithm, r.scenario, r.seed) for r in data.runs) == [
        ("happo", "Ant-2x4", 2),
        ("happo", "Walker2d-6x1", 2),
        ("madpo", "Ant-2x4", 2),
        ("madpo", "Walker2d-6x1", 2),
    ]
    assert not data.missing and set(data.tidy["seed"]) == {2}
    assert [r.cell for r in load_sweeps(tmp_path / "results", ["study"], ["grid=happo"]).runs] == [
        unfinished.name
    ]
    # outside the slice a damaged cell does not stop it (its log is never decoded); inside it, a pending
    # cell and a grid cell never started are listed as missing
    broken = write_run(sweep, "happo", "Humanoid-17x1", 1, 9).rename(
        sweep / "happo_Humanoid-17x1_s1_deadbeef"
    )
    (broken / "state.json").write_text("{damaged")
    (broken / "run.mcap").write_bytes(b"not an mcap file")
    pending = sweep / "madpo_Ant-2x4_s3_0123abcd"
    pending.mkdir()
    (pending / "state.json").write_text(
        json.dumps({"algo": "madpo", "env": "Ant-2x4", "seed": 3, "status": "pending"})
    )
    cells = sorted(p.name for p in sweep.iterdir())
    (sweep / "grid.json").write_text(json.dumps({"cells": [*cells, "happo_Ant-2x4_s3_89abcdef"]}))
    ant = load_sweeps(tmp_path / "results", ["study"], ["env=Ant-2x4"])
    assert len(ant.runs) == 5 and not ant.problems
    assert sorted(line.split(":")[0] for line in ant.missing) == [
        "study/happo_Ant-2x4_s3_89abcdef",
        "study/madpo_Ant-2x4_s3_0123abcd (madpo, Ant-2x4, seed 3)",
    ]
    with pytest.raises(ReportDataError) as refused:
        load_sweeps(tmp_path / "results", ["study"], ["env=Humanoid-18x1"])
    assert str(refused.value) == (
        "--only 'env=Humanoid-18x1': no run of the report has env Humanoid-18x1; its values: Ant-2x4, "
        "HalfCheetah-6x1, Humanoid-17x1, Walker2d-6x1"
    )


def test_madpo_report_only_with_a_bad_item_is_one_line(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from harness.cli import app

    write_run(tmp_path / "results" / "study", "happo", "Ant-2x4", 1, 9)
    args = [
        "report",
        "study",
        "--results-dir",
        str(tmp_path / "results"),
        "--reports-dir",
        str(tmp_path / "r"),
    ]
    refused = CliRunner().invoke(app, [*args, "--only", "arm=happo"])
    assert refused.exit_code == 2, refused.output
    assert refused.output.strip().splitlines() == [
        "madpo: error: --only 'arm=happo': unknown key 'arm'; valid keys: algo, env, grid, seed"
    ]
    assert not (tmp_path / "r").exists()
