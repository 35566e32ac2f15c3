"""The local executor with real worker processes: the worker cap, a SIGKILLed worker, two sweep
processes over the same results, Ctrl-C, and an end-to-end sweep of real training cells."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_runner_fakes import executions, fake_train, record_thread_env
from typer.testing import CliRunner

from harness import runstate
from harness import sweep as sweeps
from harness.cli import app
from harness.executors import ExecutorError, ExecutorSettings
from harness.executors.local import LocalExecutor
from harness.runlog import read_run

FAKES = Path(__file__).with_name("test_runner_fakes.py")
REPO = Path(__file__).resolve().parent.parent


def write_sweep(tmp_path: Path, seeds: int = 4, total_steps: int = 300) -> Path:
    path = tmp_path / "fake.yaml"
    path.write_text(
        "name: fake\nbudget: smoke\nalgorithms: [happo]\nscenarios: [HalfCheetah-6x1]\n"
        f"seeds: {seeds}\n"
        f"overrides: {{train.n_envs: 2, train.rollout_steps: 50, budget.total_steps: {total_steps}}}\n"
    )
    return path


def prepare(tmp_path: Path, seeds: int = 4) -> list[sweeps.CellPlan]:
    spec = sweeps.load_sweep(write_sweep(tmp_path, seeds))
    return sweeps.prepare(spec, sweeps.expand(spec), tmp_path / "results")


def logged_iterations(cell_dir: Path) -> list[int]:
    log = read_run(cell_dir / runstate.LOG_FILE)
    assert log.complete and log.problem is None
    return [r["iteration"] for r in log.records["iteration"]]


def test_never_more_workers_than_asked_and_a_killed_worker_is_recorded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("FAKE_SLEEP", "0.3")
    monkeypatch.setenv("FAKE_KILL_SEEDS", "2")
    plans = prepare(tmp_path, seeds=5)
    executor = LocalExecutor(ExecutorSettings(workers=2), train_fn=fake_train)
    most_at_once = 0

    def count_running() -> None:
        nonlocal most_at_once
        most_at_once = max(most_at_once, sum(runstate.is_locked(p.cell_dir) for p in plans))

    results = sweeps.run_cells(plans, executor, on_tick=count_running, tick_seconds=0.05)
    killed = next(p for p in plans if p.cell.seed == 2)
    assert results[killed.cell_dir.name] == "failed"
    assert [results[p.cell_dir.name] for p in plans if p.cell.seed != 2] == ["done"] * 4
    state = runstate.read_state(killed.cell_dir)
    assert (
        state["status"] == "failed" and "died (signal SIGKILL) while running this cell" in state["error_tail"]
    )
    assert most_at_once == 2
    assert executor.worker_starts == 3  # two, and one in place of the killed worker
    for plan in plans:
        if plan.cell.seed != 2:
            assert logged_iterations(plan.cell_dir) == [0, 1, 2]
            assert runstate.read_state(plan.cell_dir)["attempts"] == 1


def test_workers_run_single_threaded(tmp_path: Path) -> None:
    plans = prepare(tmp_path, seeds=1)
    executor = LocalExecutor(ExecutorSettings(workers=1), train_fn=record_thread_env)
    assert set(sweeps.run_cells(plans, executor).values()) == {"done"}
    env = json.loads((plans[0].cell_dir / "thread_env.json").read_text())
    assert env == {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def test_worker_functions_must_be_importable() -> None:
    with pytest.raises(ExecutorError, match="importable module-level functions"):
        LocalExecutor(ExecutorSettings(workers=1), train_fn=lambda *a: {})
    with pytest.raises(ExecutorError, match="workers=0: must be a positive integer"):
        LocalExecutor(ExecutorSettings(workers=0))


def start_sweep(sweep: Path, results: Path, workers: int, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(FAKES), str(sweep), str(results), str(workers)],
        cwd=REPO,
        env={**os.environ, **env},
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # its own process group, like a sweep started in another terminal
        # and Ctrl-C acting as in a terminal's foreground job: a test run started in the background
        # (`make test &`) ignores SIGINT, and its children would inherit that
        preexec_fn=_default_sigint,
    )


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_two_sweep_processes_never_run_a_cell_twice(tmp_path: Path) -> None:
    sweep = write_sweep(tmp_path, seeds=4)
    results = tmp_path / "results"
    env = {"FAKE_SLEEP": "0.3"}
    first = start_sweep(sweep, results, 2, env)
    second = start_sweep(sweep, results, 2, env)
    outputs = [p.communicate(timeout=240)[0] for p in (first, second)]
    assert [first.returncode, second.returncode] == [0, 0], outputs
    cell_dirs = runstate.cell_dirs(results / "fake")
    assert len(cell_dirs) == 4
    for cell_dir in cell_dirs:
        state = runstate.read_state(cell_dir)
        assert state["status"] == "done" and state["attempts"] == 1
        ran = executions(cell_dir)
        assert [i for _, i in ran] == [0, 1, 2]  # every iteration exactly once ...
        assert len({pid for pid, _ in ran}) == 1  # ... by one worker
        assert logged_iterations(cell_dir) == [0, 1, 2]


def test_ctrl_c_stops_workers_and_leaves_every_cell_resumable(tmp_path: Path) -> None:
    sweep = write_sweep(tmp_path, seeds=3, total_steps=500)  # 5 iterations of 1 s each
    results = tmp_path / "results"
    proc = start_sweep(sweep, results, 2, {"FAKE_SLEEP": "1.0"})
    deadline = time.monotonic() + 120
    root = results / "fake"
    while time.monotonic() < deadline:
        progressed = [d for d in runstate.cell_dirs(root) if (d / runstate.PROGRESS_FILE).exists()]
        if len(progressed) >= 2:
            break
        time.sleep(0.1)
    else:
        proc.kill()
        pytest.fail(f"no cell made progress: {proc.communicate()[0]}")
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in its terminal does: the whole foreground group
    output = proc.communicate(timeout=120)[0]
    assert proc.returncode == 130 and "interrupted" in output, output
    statuses = {}
    for cell_dir in runstate.cell_dirs(root):
        assert not runstate.is_locked(cell_dir)
        state = runstate.read_state(cell_dir)
        statuses[cell_dir.name] = runstate.effective_status(state, False)
        assert state["status"] in ("running", "pending"), state  # neither done nor failed
    assert sorted(statuses.values()) == ["interrupted", "interrupted", "pending"]
    interrupted = [root / name for name, status in statuses.items() if status == "interrupted"]
    assert all((d / "checkpoint.pt").exists() for d in interrupted)

    rerun = start_sweep(sweep, results, 2, {})
    output = rerun.communicate(timeout=240)[0]
    assert rerun.returncode == 0, output
    for cell_dir in runstate.cell_dirs(root):
        state = runstate.read_state(cell_dir)
        assert state["status"] == "done"
        assert state["attempts"] == (2 if cell_dir in interrupted else 1)
        assert logged_iterations(cell_dir) == [0, 1, 2, 3, 4]  # no duplicate, none missing
        if cell_dir in interrupted:
            assert executions(cell_dir)[0][1] == 0 and [i for _, i in executions(cell_dir)].count(0) == 1


@pytest.mark.slow
def test_end_to_end_real_cells_through_the_cli(tmp_path: Path) -> None:
    path = tmp_path / "real.yaml"
    path.write_text(
        "name: real\nbudget: smoke\nalgorithms: [happo]\nscenarios: [HalfCheetah-6x1]\nseeds: 2\n"
        "overrides: {train.n_envs: 2, train.rollout_steps: 50, budget.total_steps: 300}\n"
    )
    results = tmp_path / "results"
    cli = CliRunner()
    run = cli.invoke(app, ["sweep", str(path), "--workers", "2", "--results-dir", str(results)])
    assert run.exit_code == 0, run.output
    # the closing summary: what finished, how long it took, and the command that reports it
    assert re.search(
        rf"sweep real finished in \S+: 2 of 2 cells done, 0 failed; report: madpo report real "
        rf"--results-dir {re.escape(str(results))}",
        " ".join(run.output.split()),
    ), run.output
    cell_dirs = runstate.cell_dirs(results / "real")
    assert len(cell_dirs) == 2
    for cell_dir in cell_dirs:
        state = runstate.read_state(cell_dir)
        assert state["status"] == "done" and state["summary"]["env_steps"] == 300
        log = read_run(cell_dir / runstate.LOG_FILE)
        assert log.complete and [r["iteration"] for r in log.records["iteration"]] == [0, 1, 2]
        assert set(log.metadata) >= {"cell", "config", "versions"}
        assert (cell_dir / "checkpoint.pt").exists()
    again = cli.invoke(app, ["sweep", str(path), "--results-dir", str(results)])
    assert again.exit_code == 0 and "2 cells, 0 to run" in again.output
