"""One writer per run, no write through a link, a full disk that ends in one line, configs that cannot
drift, sweeps that end with the truth: each case as a careless colleague, an unlucky machine or a
hostile neighbour would meet it."""

from __future__ import annotations

import errno
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import hardening_fakes
import pytest
from fake_vec_env import make_fake_vec_env
from test_local_executor import prepare, write_sweep
from test_runner_fakes import executions, fake_train
from typer.testing import CliRunner

import madpo.envs
from harness import runner, runstate
from harness import sweep as sweeps
from harness.cli import app
from harness.executors import ExecutorError, ExecutorSettings, InProcessExecutor
from harness.executors.local import LocalExecutor
from harness.progress import list_sweeps, read_snapshot, sweep_outcome
from harness.runlog import McapSink
from madpo import checkpoint

FAKES = Path(__file__).with_name("test_runner_fakes.py")
TINY = [
    "algo=happo",
    "train.n_envs=2",
    "train.rollout_steps=50",
    "train.hidden=[16,16]",
    "budget.total_steps=300",
    "log.checkpoint_every=1",
]


def error_lines(output: str) -> list[str]:
    return [line for line in output.strip().splitlines() if line.strip()]


def temp_files(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.rglob("*") if p.name.endswith(".tmp"))


@pytest.fixture
def fake_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)


# ---- one writer per run directory


def test_a_second_train_on_one_run_dir_exits_2_naming_the_holder(tmp_path: Path, fake_env: None) -> None:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    other = runstate.CellLock(run_dir)  # another `madpo train` holding the run
    assert other.acquire()
    try:
        result = CliRunner().invoke(app, ["train", *TINY, "--run-dir", str(run_dir)])
    finally:
        other.release()
    assert result.exit_code == 2, result.output
    lines = error_lines(result.output)
    assert len(lines) == 1 and f"pid {os.getpid()} on host {socket.gethostname()}" in lines[0], lines
    assert not (run_dir / runstate.LOG_FILE).exists() and not (run_dir / runstate.CONFIG_FILE).exists()
    # once it is free, the same command trains, and gives the lock back when it ends
    done = CliRunner().invoke(app, ["train", *TINY, "--run-dir", str(run_dir)])
    assert done.exit_code == 0, done.output
    assert not runstate.is_locked(run_dir)


def test_train_into_a_cell_a_sweep_is_running_is_refused(tmp_path: Path, fake_env: None) -> None:
    plans = prepare(tmp_path, seeds=1)
    cell_dir = plans[0].cell_dir
    hardening_fakes.RELEASE.clear()
    hardening_fakes.STARTED.clear()
    sweep = threading.Thread(target=runner.run_cell, args=(cell_dir, hardening_fakes.waiting_train))
    sweep.start()
    try:
        assert hardening_fakes.STARTED.wait(30)
        result = CliRunner().invoke(app, ["train", *TINY, "--run-dir", str(cell_dir)])
    finally:
        hardening_fakes.RELEASE.set()
        sweep.join(30)
    assert result.exit_code == 2, result.output
    lines = error_lines(result.output)
    assert len(lines) == 1 and "another process is writing this run" in lines[0]
    assert f"pid {os.getpid()}" in lines[0]
    assert runstate.read_state(cell_dir)["status"] == "done"
    assert not (cell_dir / runstate.CHECKPOINT_FILE).exists()  # the refused train wrote nothing


# ---- a full disk


def test_a_full_disk_in_a_worker_stops_the_sweep_in_one_line(tmp_path: Path) -> None:
    plans = prepare(tmp_path, seeds=2)
    executor = LocalExecutor(ExecutorSettings(workers=1), train_fn=hardening_fakes.full_disk_train)
    with pytest.raises(ExecutorError) as raised:
        sweeps.run_cells(plans, executor, tick_seconds=0.1)
    message = str(raised.value)
    assert "\n" not in message and "checkpoint.pt: No space left on device" in message
    assert "the sweep stopped" in message
    for plan in plans:
        # the state is kept: the cell that met the full disk reads as interrupted and resumes later
        assert runstate.effective_status(runstate.read_state(plan.cell_dir), False) in (
            "interrupted",
            "pending",
        )
        assert temp_files(plan.cell_dir) == []


def test_a_full_disk_writing_the_sweeps_own_state_never_hangs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    plans = prepare(tmp_path, seeds=1)
    executor = LocalExecutor(ExecutorSettings(workers=1), sink_factory=hardening_fakes.failing_sink)

    def full(fd: int) -> None:  # the file system fills: every fsync from here on fails
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    outcome: dict[str, Any] = {}

    def run() -> None:
        try:
            outcome["result"] = sweeps.run_cells(plans, executor, tick_seconds=0.1)
        except ExecutorError as exc:
            outcome["error"] = str(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(45)
    hung = thread.is_alive()
    if hung:
        executor.shutdown()
    assert not hung, "the sweep waits forever for a job its dispatcher lost"
    error = outcome.get("error", "")
    assert "\n" not in error and f"{plans[0].cell_dir / runstate.STATE_FILE}: No space left" in error
    assert temp_files(plans[0].cell_dir) == []


def test_a_full_disk_during_train_is_one_line_and_keeps_the_last_checkpoint(
    tmp_path: Path, fake_env: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    run_dir = tmp_path / "run"
    saves = {"n": 0}
    real_open = open

    class FillingFile:
        """A file on a disk that fills after a few bytes."""

        def __init__(self, f: Any) -> None:
            self.f = f

        def write(self, data: bytes) -> int:
            self.f.write(data[:100])
            raise OSError(errno.ENOSPC, "No space left on device")

        def __getattr__(self, name: str) -> Any:
            return getattr(self.f, name)

        def __enter__(self) -> FillingFile:
            return self

        def __exit__(self, *exc: object) -> None:
            self.f.close()

    def opening(path: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        f = real_open(path, mode, *args, **kwargs)
        if "b" in mode and ("w" in mode or "+" in mode):
            saves["n"] += 1
            if saves["n"] >= 2:  # the first checkpoint is written, the second meets a full disk
                return FillingFile(f)
        return f

    monkeypatch.setattr(checkpoint, "open", opening, raising=False)
    result = CliRunner().invoke(app, ["train", *TINY, "eval.interval=0", "--run-dir", str(run_dir)])
    assert result.exit_code == 2, result.output
    lines = [line for line in error_lines(result.output) if line.startswith("madpo: error")]
    assert len(lines) == 1 and "checkpoint.pt: No space left on device" in lines[0], result.output
    assert "Traceback" not in result.output
    assert temp_files(run_dir) == []
    assert checkpoint.load(run_dir / runstate.CHECKPOINT_FILE)["next_iteration"] == 1


# ---- no write through a link


def test_a_lock_linked_to_a_file_outside_is_never_written_through(tmp_path: Path) -> None:
    plans = prepare(tmp_path, seeds=1)
    sweeps.run_cells(plans, InProcessExecutor(train_fn=fake_train))
    outside = tmp_path / "precious.txt"
    outside.write_text("precious\n")
    lock = plans[0].cell_dir / runstate.LOCK_FILE
    lock.unlink()
    lock.symlink_to(outside)
    with pytest.raises(runstate.RunStateError, match="symbolic link"):
        prepare(tmp_path, seeds=1)
    with pytest.raises(runstate.RunStateError, match="symbolic link"):
        runner.run_cell(plans[0].cell_dir, fake_train)
    assert outside.read_text() == "precious\n"
    result = CliRunner().invoke(
        app, ["sweep", str(tmp_path / "fake.yaml"), "--results-dir", str(tmp_path / "results")]
    )
    assert result.exit_code == 2 and "symbolic link" in result.output, result.output
    assert outside.read_text() == "precious\n"


def test_a_cell_directory_that_is_a_link_is_refused(tmp_path: Path, fake_env: None) -> None:
    plans = prepare(tmp_path, seeds=1)
    cell_dir = plans[0].cell_dir
    elsewhere = tmp_path / "elsewhere"
    cell_dir.rename(elsewhere)
    cell_dir.symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(runstate.RunStateError, match="is a symbolic link"):
        runner.run_cell(cell_dir, fake_train)
    assert not (elsewhere / runstate.LOG_FILE).exists() and executions(elsewhere) == []
    result = CliRunner().invoke(app, ["train", *TINY, "--run-dir", str(cell_dir)])
    assert result.exit_code == 2 and len(error_lines(result.output)) == 1, result.output
    assert "symbolic link" in result.output
    assert not (elsewhere / runstate.CHECKPOINT_FILE).exists()


def test_planted_temp_links_are_never_written_through(tmp_path: Path) -> None:
    outside = tmp_path / "outside"
    outside.mkdir()
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    targets = {}
    for name in (
        "checkpoint.pt.tmp",
        "run.mcap.tmp",
        f".state.json.{os.getpid()}.tmp",
        f".progress.json.{os.getpid()}.tmp",
    ):
        target = outside / name.strip(".")
        target.write_text("keep me")
        (run_dir / name).symlink_to(target)
        targets[name] = target
    checkpoint.save(run_dir / "checkpoint.pt", {"x": 1})
    sink = McapSink(run_dir / "run.mcap")
    sink.begin(0)
    sink.close()
    runstate.write_json_atomic(run_dir / runstate.STATE_FILE, {"status": "pending"})
    runstate.write_json_atomic(run_dir / runstate.PROGRESS_FILE, {"time": 1.0}, durable=False)
    assert all(target.read_text() == "keep me" for target in targets.values())
    assert checkpoint.load(run_dir / "checkpoint.pt") == {"x": 1}
    assert runstate.read_state(run_dir)["status"] == "pending"


def test_temp_files_get_unique_names_made_with_o_excl(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    names = set()
    for _ in range(20):
        fd, tmp = runstate.create_temp(path)
        os.close(fd)
        names.add(tmp.name)
        assert tmp.name.startswith(".state.json.") and tmp.name.endswith(".tmp")
    assert len(names) == 20


# ---- a cell runs the config its id names


def test_a_hand_edited_config_is_refused_in_one_line(tmp_path: Path) -> None:
    plans = prepare(tmp_path, seeds=2)
    edited = plans[0].cell_dir / runstate.CONFIG_FILE
    text = edited.read_text()
    assert "ppo_epochs:" in text
    edited.write_text(text.replace("ppo_epochs: ", "ppo_epochs: 1 #", 1))
    results = sweeps.run_cells(plans, InProcessExecutor(train_fn=fake_train))
    assert results[plans[0].cell_dir.name] == "failed" and results[plans[1].cell_dir.name] == "done"
    assert executions(plans[0].cell_dir) == []  # nothing of it ran
    state = runstate.read_state(plans[0].cell_dir)
    assert "\n" not in state["error_tail"] and "does not match the config hash" in state["error_tail"]
    assert runner.config_mismatch(plans[1].cell_dir, runstate.read_state(plans[1].cell_dir)) is None


# ---- a sweep ends with the truth


def test_sigterm_to_one_worker_puts_its_next_cell_back_and_the_sweep_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("FAKE_SLEEP", "0.4")
    plans = prepare(tmp_path, seeds=2)
    executor = LocalExecutor(ExecutorSettings(workers=1), train_fn=fake_train)
    first = plans[0].cell_dir
    signalled = {"done": False}

    def stop_the_worker() -> None:
        if not signalled["done"] and executions(first):
            signalled["done"] = True
            os.kill(int(runstate.read_state(first)["pid"]), signal.SIGTERM)

    results = sweeps.run_cells(plans, executor, on_tick=stop_the_worker, tick_seconds=0.05)
    assert signalled["done"]
    assert results[first.name] == "interrupted"
    assert results[plans[1].cell_dir.name] == "done"  # the next cell went to a fresh worker
    snapshot = read_snapshot(tmp_path / "results" / "fake")
    lines, code = sweep_outcome(snapshot, "1s", "madpo report fake")
    assert code == 1
    assert "1 interrupted" in lines[0] and "1 done" in lines[0]


def test_a_sweep_exits_0_only_when_every_cell_is_done(tmp_path: Path) -> None:
    prepare(tmp_path, seeds=2)
    root = tmp_path / "results" / "fake"
    lines, code = sweep_outcome(read_snapshot(root), "1s", "madpo report fake")
    assert code == 1 and "2 pending" in lines[0]
    plans = prepare(tmp_path, seeds=2)
    sweeps.run_cells(plans, InProcessExecutor(train_fn=fake_train))
    lines, code = sweep_outcome(read_snapshot(root), "1s", "madpo report fake")
    assert code == 0 and "2 of 2 cells done" in lines[0]


def test_a_damaged_state_field_is_one_line_never_a_silent_skip(tmp_path: Path) -> None:
    plans = prepare(tmp_path, seeds=1)
    path = plans[0].cell_dir / runstate.STATE_FILE
    state = json.loads(path.read_text())
    state["attempts"] = "many"
    path.write_text(json.dumps(state))
    with pytest.raises(sweeps.SweepError, match=r"attempts must be an integer >= 0, got 'many'"):
        prepare(tmp_path, seeds=1)
    result = CliRunner().invoke(
        app, ["sweep", str(tmp_path / "fake.yaml"), "--results-dir", str(tmp_path / "results")]
    )
    assert result.exit_code == 2 and len(error_lines(result.output)) <= 2, result.output
    assert "attempts must be" in result.output


def test_the_lock_probe_never_makes_an_acquire_fail(tmp_path: Path) -> None:
    cell_dir = tmp_path / "cell"
    cell_dir.mkdir()
    (cell_dir / runstate.LOCK_FILE).write_text("")
    probe = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from pathlib import Path; from harness.runstate import is_locked\n"
            "end = time.monotonic() + float(sys.argv[2])\n"
            "while time.monotonic() < end: is_locked(Path(sys.argv[1]))\n",
            str(cell_dir),
            "4",
        ],
        env=dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p)),
    )
    try:
        time.sleep(0.5)  # the probe is running
        refused = 0
        for _ in range(1500):
            lock = runstate.CellLock(cell_dir)
            if lock.acquire(record_pid=False):
                lock.release()
            else:
                refused += 1
    finally:
        probe.wait(30)
    assert refused == 0


def test_an_acquire_waits_out_a_probe_and_probes_do_not_conflict(tmp_path: Path) -> None:
    import fcntl

    cell_dir = tmp_path / "cell"
    cell_dir.mkdir()
    (cell_dir / runstate.LOCK_FILE).write_text("")
    fd = os.open(cell_dir / runstate.LOCK_FILE, os.O_RDONLY)  # a probe, caught holding its lock
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        assert not runstate.is_locked(cell_dir)  # a second probe meanwhile: not locked
        threading.Timer(0.05, fcntl.flock, (fd, fcntl.LOCK_UN)).start()  # the probe lets go
        lock = runstate.CellLock(cell_dir)
        assert lock.acquire()  # the acquire waited it out
        lock.release()
    finally:
        os.close(fd)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_die_with_the_sweep_process_and_leave_their_cell_resumable(tmp_path: Path) -> None:
    sweep_file = write_sweep(tmp_path, seeds=1, total_steps=3000)  # 30 iterations of 1 s
    results = tmp_path / "results"
    env = dict(os.environ, FAKE_SLEEP="1", PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    parent = subprocess.Popen([sys.executable, str(FAKES), str(sweep_file), str(results), "1"], env=env)
    try:
        deadline = time.monotonic() + 60
        cell_dir = None
        while time.monotonic() < deadline:
            dirs = runstate.cell_dirs(results / "fake")
            if dirs and runstate.read_state(dirs[0])["status"] == "running" and executions(dirs[0]):
                cell_dir = dirs[0]
                break
            time.sleep(0.1)
        assert cell_dir is not None, "the cell never started"
        worker = int(runstate.read_state(cell_dir)["pid"])
        parent.kill()
        parent.wait(10)
        deadline = time.monotonic() + 20
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(worker), "the worker outlived the sweep process"
    finally:
        if parent.poll() is None:
            parent.kill()
    state = runstate.read_state(cell_dir)
    assert runstate.effective_status(state, runstate.is_locked(cell_dir)) == "interrupted"
    assert len(executions(cell_dir)) < 30


# ---- small ones


def test_ls_counts_a_cell_with_an_empty_state_record(tmp_path: Path) -> None:
    plans = prepare(tmp_path, seeds=3)
    (plans[1].cell_dir / runstate.STATE_FILE).write_text("")
    (listing,) = list_sweeps(tmp_path / "results")
    assert listing.cells == 3 and listing.damaged == 1
    result = CliRunner().invoke(app, ["ls", "--results-dir", str(tmp_path / "results")])
    assert result.exit_code == 0, result.output
    header, row = result.output.splitlines()[:2]
    assert "damaged" in header.split() and row.split()[1] == "3"
