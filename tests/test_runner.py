"""run_cell and rerun rules, in-process with a fake train function: skip done, resume interrupted,
rerun failed only when asked, a locked cell is left to its holder; status and ls from disk."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from test_runner_fakes import executions, fake_train
from typer.testing import CliRunner

from harness import runner, runstate
from harness import sweep as sweeps
from harness.cli import app
from harness.executors import InProcessExecutor
from harness.runlog import read_run

SWEEP = """\
name: fake
budget: smoke
algorithms: [happo]
scenarios: [HalfCheetah-6x1]
seeds: 3
overrides: {train.n_envs: 2, train.rollout_steps: 50, budget.total_steps: 300}
"""
ITERATIONS = 3  # 300 steps / (2 envs x 50 steps)


def setup_sweep(tmp_path: Path, rerun_failed: bool = False) -> tuple[sweeps.SweepSpec, list[sweeps.CellPlan]]:
    path = tmp_path / "fake.yaml"
    path.write_text(SWEEP)
    spec = sweeps.load_sweep(path)
    return spec, sweeps.prepare(spec, sweeps.expand(spec), tmp_path / "results", rerun_failed)


def run_all(plans: list[sweeps.CellPlan]) -> dict[str, str]:
    return sweeps.run_cells(plans, InProcessExecutor(train_fn=fake_train))


def logged_iterations(cell_dir: Path) -> list[int]:
    log = read_run(cell_dir / runstate.LOG_FILE)
    assert log.complete and log.problem is None
    return [r["iteration"] for r in log.records["iteration"]]


def test_cells_on_disk_and_a_done_cell_is_never_run_again(tmp_path: Path) -> None:
    spec, plans = setup_sweep(tmp_path)
    root = tmp_path / "results" / "fake"
    assert (root / "sweep.yaml").read_text() == SWEEP
    assert all(plan.action == "run" and plan.status == "pending" for plan in plans)
    assert set(run_all(plans).values()) == {"done"}
    for plan in plans:
        state = runstate.read_state(plan.cell_dir)
        assert state["status"] == "done" and state["attempts"] == 1
        assert state["cell_id"] == plan.cell_dir.name and state["sweep"] == "fake"
        assert state["overrides"] == {"train.n_envs": 2, "train.rollout_steps": 50, "budget.total_steps": 300}
        assert logged_iterations(plan.cell_dir) == list(range(ITERATIONS))
        assert read_run(plan.cell_dir / runstate.LOG_FILE).metadata["cell"]["cell_id"] == plan.cell_dir.name
        assert (plan.cell_dir / runstate.CONFIG_FILE).read_text() == plan.cell.config_yaml
    _, again = setup_sweep(tmp_path)
    assert all(plan.action == "skip" and plan.status == "done" for plan in again)
    run_all(again)
    assert all(len(executions(plan.cell_dir)) == ITERATIONS for plan in plans)
    # run_cell itself refuses to repeat a done cell too (another sweep may have finished it meanwhile).
    assert runner.run_cell(plans[0].cell_dir, fake_train) == "done"
    assert len(executions(plans[0].cell_dir)) == ITERATIONS


def test_an_interrupted_cell_resumes_from_its_checkpoint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _, plans = setup_sweep(tmp_path)
    cell_dir = plans[0].cell_dir
    calls = {"n": 0}

    def interrupt_after_first_iteration(record: dict) -> None:
        calls["n"] += 1
        if calls["n"] == 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(runner, "ProgressWriter", lambda *a: interrupt_after_first_iteration)
    with pytest.raises(KeyboardInterrupt):
        runner.run_cell(cell_dir, fake_train)
    monkeypatch.undo()
    state = runstate.read_state(cell_dir)
    assert state["status"] == "running" and not runstate.is_locked(cell_dir)
    assert runstate.effective_status(state, runstate.is_locked(cell_dir)) == runstate.INTERRUPTED
    _, again = setup_sweep(tmp_path)
    assert again[0].status == "interrupted" and again[0].action == "resume"
    run_all(again)
    state = runstate.read_state(cell_dir)
    assert state["status"] == "done" and state["attempts"] == 2
    assert [i for _, i in executions(cell_dir)] == [0, 1, 2]  # iteration 0 was checkpointed, not redone
    assert logged_iterations(cell_dir) == [0, 1, 2]


def test_a_failed_cell_is_recorded_and_rerun_only_when_asked(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("FAKE_FAIL_SEEDS", "2")
    _, plans = setup_sweep(tmp_path)
    results = run_all(plans)
    failed = next(plan for plan in plans if plan.cell.seed == 2)
    assert results[failed.cell_dir.name] == "failed"
    assert sorted(results.values()) == ["done", "done", "failed"]  # the others went on
    state = runstate.read_state(failed.cell_dir)
    assert state["status"] == "failed" and "RuntimeError: fake failure of seed 2" in state["error_tail"]
    assert "Traceback" in state["error_tail"]
    assert read_run(failed.cell_dir / runstate.LOG_FILE).records["iteration"][0]["iteration"] == 0  # log kept
    monkeypatch.delenv("FAKE_FAIL_SEEDS")
    _, again = setup_sweep(tmp_path)
    assert [p.action for p in again if p.cell.seed == 2] == ["skip"]
    run_all(again)
    assert runstate.read_state(failed.cell_dir)["status"] == "failed"
    _, rerun = setup_sweep(tmp_path, rerun_failed=True)
    assert [(p.status, p.action) for p in rerun if p.cell.seed == 2] == [("failed", "resume")]
    run_all(rerun)
    state = runstate.read_state(failed.cell_dir)
    assert state["status"] == "done" and state["attempts"] == 2 and state["error_tail"] is None
    assert logged_iterations(failed.cell_dir) == [0, 1, 2]


def test_a_cell_locked_by_another_process_is_skipped(tmp_path: Path) -> None:
    _, plans = setup_sweep(tmp_path)
    cell_dir = plans[0].cell_dir
    with runstate.holding_lock(cell_dir) as held:
        assert held
        assert runner.run_cell(cell_dir, fake_train) == runner.LOCKED
        _, again = setup_sweep(tmp_path)
        assert (again[0].status, again[0].action) == ("running", "skip")
    assert executions(cell_dir) == []
    assert runstate.read_state(cell_dir)["status"] == "pending"


def test_a_damaged_state_record_is_a_one_line_error_and_keeps_the_files(tmp_path: Path) -> None:
    _, plans = setup_sweep(tmp_path)
    run_all(plans[:1])
    state_path = plans[0].cell_dir / runstate.STATE_FILE
    state_path.write_text("{not json")
    with pytest.raises(sweeps.SweepError, match=r"state.json: unreadable state record.*delete that file"):
        setup_sweep(tmp_path)
    assert (plans[0].cell_dir / runstate.LOG_FILE).exists()
    state_path.unlink()  # as the message says: the cell is recreated and resumes from its checkpoint
    _, again = setup_sweep(tmp_path)
    assert again[0].action == "resume"
    run_all(again[:1])
    assert runstate.read_state(plans[0].cell_dir)["status"] == "done"
    assert [i for _, i in executions(plans[0].cell_dir)] == [0, 1, 2]  # nothing redone
    assert logged_iterations(plans[0].cell_dir) == [0, 1, 2]


def test_status_and_ls_read_the_sweep_from_disk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FAKE_FAIL_SEEDS", "2")
    _, plans = setup_sweep(tmp_path)
    run_all(plans[:2])
    results = str(tmp_path / "results")
    cli = CliRunner()
    status = cli.invoke(app, ["status", "fake", "--results-dir", results, "--all"])
    assert status.exit_code == 0, status.output
    assert "sweep fake: 3 cells: 1 done, 0 running, 1 failed, 1 pending" in status.output
    assert "RuntimeError: fake failure of seed 2" in status.output
    ls = cli.invoke(app, ["ls", "--results-dir", results])
    assert ls.exit_code == 0, ls.output
    row = next(line for line in ls.output.splitlines() if line.startswith("fake"))
    assert row.split()[:7] == ["fake", "3", "1", "0", "0", "1", "1"]
    unknown = cli.invoke(app, ["status", "nope", "--results-dir", results])
    assert unknown.exit_code == 2
    assert "no sweep 'nope' under" in unknown.output and "sweeps there: fake" in unknown.output
    empty = cli.invoke(app, ["ls", "--results-dir", str(tmp_path / "none")])
    assert empty.exit_code == 0 and "no sweeps under" in empty.output
    # --watch keeps watching while a cell is pending, and stops by itself once none is left to run
    watched: list[int] = []

    def run_the_last_cell(seconds: float) -> None:  # the watch's refresh pause (and the runner's)
        watched.append(1)
        if len(watched) == 2:
            run_all(plans[2:])
        if len(watched) > 100:  # a watch that never stops: Ctrl-C it, and the assertions below fail
            raise KeyboardInterrupt

    monkeypatch.setattr(time, "sleep", run_the_last_cell)
    watch = cli.invoke(app, ["status", "fake", "--results-dir", results, "--watch"])
    assert watch.exit_code == 0, watch.output
    assert "nothing left to run: sweep fake: 3 cells: 2 done, 0 running, 1 failed, 0 pending" in " ".join(
        watch.output.split()
    )
    assert len(watched) >= 2  # it refreshed while the cell was pending
