"""A sweep name reused with another grid: refused unless --replace-grid, and done cells never hidden."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness import runstate
from harness import sweep as sweeps
from harness.cli import app
from harness.progress import read_snapshot

TINY = "overrides: {train.n_envs: 2, train.rollout_steps: 50, budget.total_steps: 300}\n"


def sweep_file(tmp_path: Path, seeds: str, file: str = "x.yaml") -> Path:
    path = tmp_path / file
    path.write_text(
        f"name: same\nbudget: smoke\nalgorithms: [happo]\nscenarios: [HalfCheetah-6x1]\nseeds: {seeds}\n"
        + TINY
    )
    return path


def prepare(path: Path, results: Path, replace_grid: bool = False) -> list[sweeps.CellPlan]:
    spec = sweeps.load_sweep(path)
    return sweeps.prepare(spec, sweeps.expand(spec), results, replace_grid=replace_grid)


def finish(plans: list[sweeps.CellPlan]) -> list[str]:
    for plan in plans:
        runstate.update_state(plan.cell_dir, status="done")
    return [plan.cell.cell_id for plan in plans]


def test_another_grid_under_the_same_name_is_refused_in_one_line(tmp_path: Path) -> None:
    results = tmp_path / "results"
    done = finish(prepare(sweep_file(tmp_path, "[1, 2]"), results))
    root = results / "same"
    before = {p.name: p.read_bytes() for p in root.iterdir() if p.is_file()}
    other = sweep_file(tmp_path, "[3, 4]", "other.yaml")
    with pytest.raises(sweeps.SweepError) as refused:
        prepare(other, results)
    message = str(refused.value)
    assert "\n" not in message and message.startswith(f"{other}: the grid of sweep 'same'")
    assert "has 2 cells this file does not (2 of them done" in message and "--replace-grid" in message
    # nothing was written: the recorded grid and sweep file are the first one's, no cell of seeds 3-4
    assert {p.name: p.read_bytes() for p in root.iterdir() if p.is_file()} == before
    assert runstate.read_grid(root) == done and len(runstate.cell_dirs(root)) == 2


def test_replacing_the_grid_keeps_its_done_cells_in_status_and_the_report(tmp_path: Path) -> None:
    from harness.report.runs import load_sweeps

    results = tmp_path / "results"
    first = prepare(sweep_file(tmp_path, "[1, 2, 3]"), results)
    done = finish(first[:2])  # seed 3 never ran
    plans = prepare(sweep_file(tmp_path, "[4]", "other.yaml"), results, replace_grid=True)
    root = results / "same"
    new = [plan.cell.cell_id for plan in plans]
    assert runstate.read_grid(root) == new + done  # the never-run cell of the old grid drops out
    snapshot = read_snapshot(root)
    assert {row.cell_id: row.status for row in snapshot.rows} == {
        done[0]: "done",
        done[1]: "done",
        new[0]: "pending",
    }
    data = load_sweeps(results, ["same"])
    assert {r.cell for r in data.runs} >= set(done)
    assert not any(d in line for d in done for line in data.left_out)
    # the same new file again: the kept cells are no longer this grid's to drop, so it runs as it is
    again = prepare(sweep_file(tmp_path, "[4]", "other.yaml"), results)
    assert [p.cell.cell_id for p in again] == new and runstate.read_grid(root) == new + done


def test_a_grid_that_adds_cells_needs_no_flag(tmp_path: Path) -> None:
    results = tmp_path / "results"
    done = finish(prepare(sweep_file(tmp_path, "[1]"), results))
    plans = prepare(sweep_file(tmp_path, "[1, 2]"), results)
    assert [p.cell.cell_id for p in plans][0] == done[0] and plans[0].action == "skip"
    assert len(runstate.read_grid(results / "same")) == 2


def test_madpo_sweep_refuses_without_replace_grid_and_keeps_done_cells_with_it(tmp_path: Path) -> None:
    results = tmp_path / "results"
    done = finish(prepare(sweep_file(tmp_path, "[1, 2]"), results))
    subset = sweep_file(tmp_path, "[1]", "subset.yaml")
    runner = CliRunner()
    args = ["sweep", str(subset), "--results-dir", str(results), "--executor", "inprocess"]
    refused = runner.invoke(app, args)
    assert refused.exit_code == 2, refused.output
    assert len(refused.output.strip().splitlines()) == 1 and "--replace-grid" in refused.output
    replaced = runner.invoke(app, [*args, "--replace-grid"])  # seed 1 is done already: nothing runs
    assert replaced.exit_code == 0, replaced.output
    assert runstate.read_grid(results / "same") == done
    status = runner.invoke(app, ["status", "same", "--results-dir", str(results)])
    assert "2 cells: 2 done" in status.output, status.output
