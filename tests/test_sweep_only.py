"""`madpo sweep --only`: a slice of a grid runs now, the rest stays recorded and pending for later."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness import runstate
from harness import sweep as sweeps
from harness.cli import app
from harness.progress import read_snapshot

GRID = (
    "name: sliced\nbudget: smoke\nalgorithms: [happo, mappo]\nscenarios: [HalfCheetah-6x1, HalfCheetah-2x3]\n"
    "seeds: 2\noverrides: {train.n_envs: 2, train.rollout_steps: 50, budget.total_steps: 100}\n"
)


@pytest.fixture(scope="module")
def cells(tmp_path_factory: pytest.TempPathFactory) -> list[sweeps.Cell]:
    path = tmp_path_factory.mktemp("only") / "sliced.yaml"
    path.write_text(GRID)
    return sweeps.expand(sweeps.load_sweep(path))


def test_only_keeps_the_matching_cells_in_grid_order(cells: list[sweeps.Cell]) -> None:
    picked = sweeps.select_cells(cells, ["env=HalfCheetah-2x3"])
    assert [c.cell_id for c in picked] == [c.cell_id for c in cells if c.env == "HalfCheetah-2x3"]
    assert len(picked) == 4
    both = sweeps.select_cells(cells, ["env=HalfCheetah-2x3,HalfCheetah-6x1", "seed=2", "algo=mappo"])
    assert [(c.algo, c.env, c.seed) for c in both] == [
        ("mappo", "HalfCheetah-6x1", 2),
        ("mappo", "HalfCheetah-2x3", 2),
    ]


@pytest.mark.parametrize(
    ("item", "expected"),
    [
        ("env", "expected KEY=VALUE"),
        ("env=", "expected KEY=VALUE"),
        ("scenario=HalfCheetah-2x3", "unknown key 'scenario'; valid keys: algo, env, grid, seed"),
        ("env=Walker2d-6x1", "no cell of the grid has env Walker2d-6x1; its values: HalfCheetah-2x3"),
        ("seed=1,9", "no cell of the grid has seed 9; its values: 1, 2"),
    ],
)
def test_a_bad_only_item_is_one_line_naming_it(cells: list[sweeps.Cell], item: str, expected: str) -> None:
    with pytest.raises(sweeps.SweepError) as refused:
        sweeps.select_cells(cells, [item])
    message = str(refused.value)
    assert "\n" not in message and message.startswith(f"--only {item!r}") and expected in message


def test_keys_that_match_no_cell_together_are_refused(cells: list[sweeps.Cell]) -> None:
    with pytest.raises(sweeps.SweepError, match="no cell of the grid matches all of them"):
        sweeps.select_cells(cells, ["seed=1", "seed=2"])


def test_madpo_sweep_only_runs_the_slice_and_leaves_the_rest_pending(tmp_path: Path) -> None:
    path = tmp_path / "sliced.yaml"
    path.write_text(GRID)
    results = tmp_path / "results"
    runner = CliRunner()
    args = ["sweep", str(path), "--results-dir", str(results), "--executor", "inprocess"]
    first = runner.invoke(app, [*args, "--only", "env=HalfCheetah-6x1", "--only", "seed=1"])
    assert first.exit_code == 0, first.output
    assert "sweep sliced: 2 cells (--only: 2 of 8), 2 to run" in first.output
    assert "--only ran 2 of the grid's 8 cells; the others are untouched" in first.output
    root = results / "sliced"
    statuses = {row.cell_id: row.status for row in read_snapshot(root).rows}
    assert len(runstate.read_grid(root)) == 8 and len(statuses) == 8  # the whole grid is recorded
    done = sorted(cell for cell, status in statuses.items() if status == "done")
    assert len(done) == 2 and all("HalfCheetah-6x1_s1" in cell for cell in done)
    assert sorted(statuses.values()).count("pending") == 6
    rest = runner.invoke(app, args)  # the plain command then runs what the slice left
    assert rest.exit_code == 0, rest.output
    assert "sweep sliced: 8 cells, 6 to run" in rest.output
    assert read_snapshot(root).count("done") == 8


def test_madpo_sweep_only_with_an_unknown_value_writes_nothing(tmp_path: Path) -> None:
    path = tmp_path / "sliced.yaml"
    path.write_text(GRID)
    results = tmp_path / "results"
    refused = CliRunner().invoke(
        app,
        ["sweep", str(path), "--results-dir", str(results), "--executor", "inprocess", "--only", "algo=a2c"],
    )
    assert refused.exit_code == 2, refused.output
    assert refused.output.strip().splitlines() == [
        "madpo: error: --only 'algo=a2c': no cell of the grid has algo a2c; its values: happo, mappo"
    ]
    assert not results.exists()


def test_dry_run_with_only_lists_the_slice(tmp_path: Path) -> None:
    path = tmp_path / "sliced.yaml"
    path.write_text(GRID)
    shown = CliRunner().invoke(
        app, ["sweep", str(path), "--dry-run", "--results-dir", str(tmp_path / "r"), "--only", "algo=mappo"]
    )
    assert shown.exit_code == 0, shown.output
    assert "4 cells (4 new); a run would start or resume 4" in shown.output
    assert "happo_" not in shown.output


def prepared(tmp_path: Path) -> tuple[Path, Path, list[sweeps.CellPlan]]:
    """The sliced sweep's file, results directory and plans, every cell prepared and pending."""
    path = tmp_path / "sliced.yaml"
    path.write_text(GRID)
    results = tmp_path / "results"
    spec = sweeps.load_sweep(path)
    return path, results, sweeps.prepare(spec, sweeps.expand(spec), results)


def test_rerun_failed_with_only_resets_the_slice_alone(tmp_path: Path) -> None:
    path, results, plans = prepared(tmp_path)
    inside = next(p for p in plans if p.cell.env == "HalfCheetah-6x1" and p.cell.seed == 1)
    outside = next(p for p in plans if p.cell.env == "HalfCheetah-2x3")
    for plan in (inside, outside):
        runstate.update_state(plan.cell_dir, status="failed", error_tail="boom")
    args = ["sweep", str(path), "--results-dir", str(results), "--executor", "inprocess"]
    ran = CliRunner().invoke(
        app, [*args, "--only", "env=HalfCheetah-6x1", "--only", "seed=1", "--rerun-failed"]
    )
    assert ran.exit_code == 0, ran.output
    assert "--only: 2 of 8), 2 to run" in ran.output
    assert runstate.read_state(inside.cell_dir)["status"] == "done"
    kept = runstate.read_state(outside.cell_dir)  # outside the slice: its failure and error stay
    assert (kept["status"], kept["error_tail"]) == ("failed", "boom")


def test_a_failed_cell_in_the_slice_exits_1_and_says_how_to_report_it(tmp_path: Path) -> None:
    path, results, plans = prepared(tmp_path)
    for plan in plans:
        if plan.cell.algo == "mappo":
            runstate.update_state(plan.cell_dir, status="done")
    failed = next(p for p in plans if p.cell.algo == "happo" and p.cell.env == "HalfCheetah-2x3")
    runstate.update_state(failed.cell_dir, status="failed", error_tail="boom")
    args = [
        "sweep",
        str(path),
        "--results-dir",
        str(results),
        "--executor",
        "inprocess",
        "--only",
        "algo=mappo",
    ]
    clean = CliRunner().invoke(app, args)  # the failure lies outside the slice: it does not count
    assert clean.exit_code == 0, clean.output
    assert f"report: madpo report sliced --results-dir {results} --only algo=mappo" in clean.output
    ended = CliRunner().invoke(app, [*args[:-1], "env=HalfCheetah-2x3"])
    assert ended.exit_code == 1, ended.output
    assert "with 1 of 4 cells not done: 1 failed; 3 done" in ended.output  # its other cells ran
