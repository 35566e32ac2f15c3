"""The slurm executor against a real single-node Slurm cluster on localhost (tests/slurm_cluster.py).

The cluster (munged, mariadb, slurmdbd, slurmctld, slurmd) is brought up once per session; the tests are
skipped, with the reason, only when Slurm is not installed and cannot be installed here. Each sweep trains
real tiny runs (HalfCheetah-6x1, 2 envs x 50 steps per iteration, a checkpoint every iteration).
"""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from slurm_cluster import (
    TEMP_PREFIX,
    Daemon,
    LocalSlurmCluster,
    SlurmClusterError,
    _process_start_ticks,
    ensure_installed,
    local_cluster,
    stop_abandoned_clusters,
)
from typer.testing import CliRunner

from harness import runstate
from harness import sweep as sweeps
from harness.cli import app
from harness.executors import (
    CANCELLED,
    INTERRUPTED,
    ExecutorError,
    ExecutorSettings,
    SlurmSettings,
    make_executor,
)
from harness.executors.slurm import (
    SUBMITIT_DIR,
    VANISHED,
    SlurmExecutor,
    record_slurm_end,
    refresh_cells,
    task_states,
)
from harness.runlog import read_run

STEPS_PER_ITERATION = 100  # train.n_envs=2 x train.rollout_steps=50
TINY = {"train.n_envs": 2, "train.rollout_steps": 50}


@pytest.fixture(scope="session")
def slurm_cluster() -> Iterator[LocalSlurmCluster]:
    reason = ensure_installed()
    if reason is not None:
        pytest.skip(f"no local Slurm cluster: {reason}")
    with local_cluster() as cluster:
        yield cluster


def write_sweep(
    directory: Path, name: str, algorithms: list[str], seeds: list[int], total_steps: int
) -> Path:
    """A sweep file of tiny HalfCheetah-6x1 runs, run through the Slurm executor."""
    path = directory / f"{name}.yaml"
    path.write_text(
        f"name: {name}\nbudget: smoke\nalgorithms: {algorithms}\nscenarios: [HalfCheetah-6x1]\n"
        f"seeds: {seeds}\noverrides: {{{', '.join(f'{k}: {v}' for k, v in TINY.items())}, "
        f"budget.total_steps: {total_steps}}}\n"
        "executor:\n  slurm: {time_limit_min: 10, array_parallelism: 2, cpus_per_task: 1}\n"
    )
    return path


def make_cell(directory: Path, algo: str, seed: int, total_steps: int) -> Path:
    """One pending cell on disk, prepared by the sweep code from a one-cell sweep file; a second call
    for the same directory adds its cell beside the first (the one-cell grid replaces the recorded one)."""
    name = directory.name
    spec = sweeps.load_sweep(write_sweep(directory.parent, name, [algo], [seed], total_steps))
    (plan,) = sweeps.prepare(spec, sweeps.expand(spec), directory.parent, replace_grid=True)
    return plan.cell_dir


def slurm_executor(**slurm: object) -> SlurmExecutor:
    settings = ExecutorSettings(slurm=SlurmSettings(**{"time_limit_min": 10, **slurm}))  # type: ignore[arg-type]
    executor = make_executor("slurm", settings)
    assert isinstance(executor, SlurmExecutor)
    executor._cache.poll_seconds = 0.5  # the tests wait on seconds, not minutes
    return executor


def wait_for_iteration(cell_dir: Path, iteration: int, timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        progress = runstate.read_progress(cell_dir)
        if progress is not None and (progress.get("iteration") or 0) >= iteration:
            return
        time.sleep(0.1)
    raise AssertionError(f"{cell_dir.name} did not reach iteration {iteration} in {timeout_s:.0f} s")


def wait_until(predicate, what: str, timeout_s: float = 60.0) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def assert_complete_log(cell_dir: Path, total_steps: int) -> None:
    """The cell is done once, its log is complete and holds every iteration exactly once, in order."""
    state = runstate.read_state(cell_dir)
    assert state["status"] == "done", state.get("error_tail")
    log = read_run(cell_dir / runstate.LOG_FILE)
    assert log.complete and log.problem is None
    iterations = [r["iteration"] for r in log.records["iteration"]]
    assert iterations == list(range(total_steps // STEPS_PER_ITERATION))
    assert [r["env_steps"] for r in log.records["iteration"]][-1] == total_steps
    assert log.metadata["cell"]["cell_id"] == cell_dir.name


def slurm_field(cluster: LocalSlurmCluster, job_id: str, name: str) -> str:
    out = cluster.run("scontrol", "show", "job", job_id).stdout
    return next(word.split("=", 1)[1] for word in out.split() if word.startswith(f"{name}="))


# ---- the cluster itself


@pytest.mark.slurm
def test_cluster_daemons_listen_on_loopback_only(slurm_cluster: LocalSlurmCluster) -> None:
    assert slurm_cluster.node_state() == "idle"
    pids = {d.pid for d in slurm_cluster.daemons}
    assert [d.name for d in slurm_cluster.daemons] == [
        "munged",
        "mariadbd",
        "slurmdbd",
        "slurmctld",
        "slurmd",
    ]
    assert all(d.alive() for d in slurm_cluster.daemons)
    # Every TCP socket our daemons listen on, from /proc: its local address must be 127.0.0.1.
    inodes = set()
    for pid in pids:
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            target = os.readlink(fd)
            if target.startswith("socket:["):
                inodes.add(target[len("socket:[") : -1])
    listening = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:  # 0A: LISTEN
                listening.append(fields[1])
    assert len(listening) == 4  # mariadb, slurmdbd, slurmctld, slurmd (munge is a unix socket)
    assert all(address.startswith("0100007F:") for address in listening), listening


@pytest.mark.slurm
def test_cluster_refuses_a_used_directory_and_a_bad_record(tmp_path: Path, slurm_cluster: object) -> None:
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "something").write_text("x")
    from slurm_cluster import start_local_cluster

    with pytest.raises(SlurmClusterError, match="not empty"):
        start_local_cluster(tmp_path / "busy")
    with pytest.raises(SlurmClusterError, match="no cluster recorded"):
        LocalSlurmCluster.load(tmp_path / "busy")
    (tmp_path / "busy" / "daemons.json").write_text("{not json")
    with pytest.raises(SlurmClusterError, match="damaged record"):
        LocalSlurmCluster.load(tmp_path / "busy")


def test_abandoned_clusters_are_stopped_by_their_recorded_ids_and_others_are_left_alone() -> None:
    """A test session killed with SIGKILL leaves its daemons; the next session stops them by their ids."""
    dead_owner = subprocess.Popen(["true"])
    dead_owner.wait()
    clusters = []
    for owner in ((dead_owner.pid, 1), (os.getpid(), _process_start_ticks(os.getpid()))):
        daemon = subprocess.Popen(["sleep", "60"])
        root = Path(tempfile.mkdtemp(prefix=TEMP_PREFIX))
        ticks = _process_start_ticks(daemon.pid)
        assert ticks is not None
        cluster = LocalSlurmCluster(root, [Daemon("sleep", daemon.pid, ticks, root / "x.log")], True, owner)
        cluster.save()
        clusters.append((cluster, daemon))
    try:
        stopped = stop_abandoned_clusters()
        (abandoned, abandoned_daemon), (live, live_daemon) = clusters
        assert abandoned.root in stopped and live.root not in stopped
        # stop() reaps its children itself, so the processes' own ids are checked, not Popen's return codes.
        assert _process_start_ticks(abandoned_daemon.pid) is None and not abandoned.root.exists()
        assert live_daemon.poll() is None and live.daemons[0].alive()
    finally:
        clusters[1][0].stop()
    assert _process_start_ticks(clusters[1][1].pid) is None


def test_without_root_the_cluster_says_why(monkeypatch: pytest.MonkeyPatch) -> None:
    import slurm_cluster

    monkeypatch.setattr(slurm_cluster.os, "geteuid", lambda: 1000)
    monkeypatch.setattr(slurm_cluster, "missing_binaries", lambda: ["slurmd", "munged"])
    assert ensure_installed() == "Slurm is not installed (slurmd, munged missing) and we are not root"
    with pytest.raises(SlurmClusterError, match="not installed: slurmd, munged"):
        slurm_cluster.start_local_cluster()
    monkeypatch.setattr(slurm_cluster, "missing_binaries", lambda: [])
    assert ensure_installed() is None
    with pytest.raises(SlurmClusterError, match="runs as root"):
        slurm_cluster.start_local_cluster()


# ---- settings


def test_how_a_task_ended_is_recorded_only_for_its_own_cell_and_only_a_crash_fails_it(tmp_path: Path) -> None:
    cell = make_cell(tmp_path / "ends", "happo", 1, 300)
    stderr = tmp_path / "task.err"
    stderr.write_text("line one\nslurmstepd: error: Detected 1 oom_kill event\n")
    runstate.update_state(cell, status="running", slurm_job_id="7_1", slurm_stderr=str(stderr))

    assert record_slurm_end(cell, "6_0", "OUT_OF_MEMORY") == "running"  # an older task: nothing changes
    assert "slurm_state" not in runstate.read_state(cell)
    with runstate.holding_lock(cell):  # its process still holds the cell: it records its own end
        assert record_slurm_end(cell, "7_1", "OUT_OF_MEMORY") is None
    assert record_slurm_end(cell, "7_1", "TIMEOUT") == "running"  # resumable from its checkpoint
    assert runstate.read_state(cell)["slurm_state"] == "TIMEOUT"
    assert record_slurm_end(cell, "7_1", "OUT_OF_MEMORY") == "failed"
    state = runstate.read_state(cell)
    assert (
        state["error_tail"]
        == "slurm job 7_1 ended OUT_OF_MEMORY\nline one\nslurmstepd: error: Detected 1 oom_kill event"
    )
    assert record_slurm_end(cell, "7_1", "CANCELLED") == "failed"  # a failed cell stays failed
    assert runstate.read_state(cell)["slurm_state"] == "OUT_OF_MEMORY"


@pytest.mark.parametrize(
    ("slurm", "message"),
    [
        ({"time_limit_min": 0}, "time_limit_min=0: must be a positive integer"),
        ({"array_parallelism": "4"}, "array_parallelism='4': must be a positive integer"),
        ({"cpus_per_task": True}, "cpus_per_task=True"),
        ({"max_requeues": -1}, "max_requeues=-1"),
        ({"mem_gb": 0}, "mem_gb=0"),
        ({"partition": " "}, "partition=' '"),
        ({"additional": {"hold": "1"}}, "'hold' is set by madpo"),
    ],
)
def test_bad_slurm_settings_are_one_line_errors(slurm: dict, message: str) -> None:
    with pytest.raises(ExecutorError, match=message) as error:
        SlurmExecutor(ExecutorSettings(slurm=SlurmSettings(**slurm)))
    assert "\n" not in str(error.value)


@pytest.mark.slurm
def test_unknown_partition_is_refused_before_anything_is_submitted(slurm_cluster: LocalSlurmCluster) -> None:
    with pytest.raises(
        ExecutorError, match="partition='nosuchpartition': not usable here .*not found"
    ) as error:
        slurm_executor(partition="nosuchpartition")
    assert "\n" not in str(error.value)
    assert slurm_executor(partition="debug").settings.partition == "debug"


@pytest.mark.slurm
def test_an_array_sbatch_refuses_leaves_the_cells_unrecorded(tmp_path: Path, slurm_cluster: object) -> None:
    cell = make_cell(tmp_path / "refused", "happo", 1, 300)
    executor = slurm_executor(additional={"constraint": "nosuchfeature"})
    with pytest.raises(ExecutorError, match="sbatch refused the array for .*refused: .*feature") as error:
        executor.map_cells([cell])
    assert "\n" not in str(error.value)
    state = runstate.read_state(cell)
    assert "slurm_job_id" not in state and state["status"] == "pending" and executor.job_ids == []


def test_without_slurm_commands_madpo_sweep_fails_in_one_line_and_prepares_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import harness.executors.slurm as slurm_executor_module

    monkeypatch.setattr(slurm_executor_module.shutil, "which", lambda name: None)
    sweep_file = write_sweep(tmp_path, "nowhere", ["happo"], [1], 300)
    results = tmp_path / "results"
    result = CliRunner().invoke(
        app, ["sweep", str(sweep_file), "--executor", "slurm", "--results-dir", str(results), "--detach"]
    )
    assert result.exit_code == 2
    assert "needs Slurm's sbatch, srun, squeue, sacct on PATH" in result.output
    assert not results.exists()


# ---- sweeps through Slurm


@pytest.mark.slurm
def test_madpo_sweep_submits_one_array_then_follows_it_to_the_end(
    tmp_path: Path, slurm_cluster: LocalSlurmCluster
) -> None:
    sweep_file = write_sweep(tmp_path, "tiny", ["happo", "mappo"], [1, 2], 300)
    results = tmp_path / "results"
    cli = CliRunner()
    command = ["sweep", str(sweep_file), "--executor", "slurm", "--results-dir", str(results)]

    # --detach returns once the array is submitted; every cell records its task before any task starts.
    submitted = cli.invoke(app, [*command, "--detach"])
    assert submitted.exit_code == 0, submitted.output
    cells = runstate.cell_dirs(results / "tiny")
    assert len(cells) == 4
    job_ids = [runstate.read_state(cell)["slurm_job_id"] for cell in cells]
    (array_id,) = {job_id.split("_")[0] for job_id in job_ids}
    assert f"(jobs {', '.join(sorted(job_ids, key=lambda j: int(j.split('_')[1])))})" in submitted.output
    assert sorted(job_ids) == [f"{array_id}_{i}" for i in range(4)]
    script = (results / "tiny" / SUBMITIT_DIR / array_id / f"{array_id}_submission.sh").read_text()
    assert "--array=0-3%2" in script and "--cpus-per-task=1" in script and "--time=10" in script

    # Run again without --detach: it follows the queued or running tasks (submits none) to the end.
    followed = cli.invoke(app, command)
    assert followed.exit_code == 0, followed.output
    for cell in cells:
        assert_complete_log(cell, 300)
        state = runstate.read_state(cell)
        assert state["attempts"] == 1 and state["slurm_job_id"] in job_ids
    # The cells are done when their results are written; Slurm sees each task end a moment later.
    wait_until(lambda: task_states(job_ids) == dict.fromkeys(job_ids, "COMPLETED"), "COMPLETED in sacct")

    def allocations_in_accounting() -> list[str]:
        out = slurm_cluster.run("sacct", "--allocations", "--noheader", "--format=JobID%30").stdout
        return [line for line in out.split() if line.startswith(f"{array_id}_")]

    # squeue can report a task COMPLETED before slurmdbd has recorded it: wait for the accounting too,
    # then check that exactly the four tasks of the one array ever ran (nothing was submitted again).
    wait_until(lambda: len(allocations_in_accounting()) >= 4, "4 allocations in sacct")
    assert sorted(allocations_in_accounting()) == sorted(job_ids)

    # Once done, the sweep submits nothing; `madpo status` reads it all from disk.
    again = cli.invoke(app, [*command, "--detach"])
    assert again.exit_code == 0 and "0 to run" in again.output, again.output
    status = cli.invoke(app, ["status", "tiny", "--results-dir", str(results)])
    assert status.exit_code == 0 and "4 done" in status.output, status.output


@pytest.mark.slurm
def test_scancel_mid_run_is_recorded_and_a_resubmission_resumes_from_the_checkpoint(
    tmp_path: Path, slurm_cluster: LocalSlurmCluster
) -> None:
    total = 3000
    cell = make_cell(tmp_path / "cancel", "happo", 3, total)
    executor = slurm_executor()
    (job,) = executor.map_cells([cell])
    first_id = job.job_id  # type: ignore[attr-defined]
    wait_for_iteration(cell, 3)

    # While it runs, submitting the cell again follows the running task instead of submitting another.
    (same,) = executor.map_cells([cell])
    assert same.job_id == first_id  # type: ignore[attr-defined]
    assert executor.job_ids == [first_id]

    slurm_cluster.run("scancel", first_id)
    wait_until(lambda: job.done(), "the cancelled task to end")
    assert job.state == INTERRUPTED
    assert job.result() == "interrupted"
    state = runstate.read_state(cell)
    assert state["slurm_state"] == "CANCELLED" and state["status"] == "running"
    assert runstate.effective_status(state, runstate.is_locked(cell)) == runstate.INTERRUPTED
    kept = read_run(cell / runstate.LOG_FILE).records["iteration"]
    assert 3 <= len(kept) < total // STEPS_PER_ITERATION

    cli = CliRunner()
    status = cli.invoke(app, ["status", "cancel", "--results-dir", str(tmp_path)])
    assert status.exit_code == 0 and "1 interrupted" in status.output, status.output

    # Resubmit the sweep: a new task resumes the cell from its checkpoint and `madpo sweep` waits for it.
    command = ["sweep", str(tmp_path / "cancel.yaml"), "--executor", "slurm", "--results-dir", str(tmp_path)]
    resubmitted = cli.invoke(app, command)
    assert resubmitted.exit_code == 0 and "1 resuming" in resubmitted.output, resubmitted.output
    assert_complete_log(cell, total)
    state = runstate.read_state(cell)
    assert state["attempts"] == 2 and state["slurm_job_id"] not in (first_id, None)
    assert any(name.startswith("resume/") for name in read_run(cell / runstate.LOG_FILE).metadata)


@pytest.mark.slurm
def test_sigusr2_requeues_the_same_task_which_resumes_from_the_checkpoint(
    tmp_path: Path, slurm_cluster: LocalSlurmCluster
) -> None:
    """SIGUSR2 is what Slurm sends `signal_delay_s` before the time limit (or on preemption)."""
    total = 2000
    cell = make_cell(tmp_path / "requeue", "mappo", 4, total)
    executor = slurm_executor()
    (job,) = executor.map_cells([cell])
    wait_for_iteration(cell, 3)
    slurm_cluster.run("scancel", "--signal=USR2", job.job_id)  # type: ignore[attr-defined]
    assert executor.wait([job]) == {cell.name: "done"}
    assert_complete_log(cell, total)
    state = runstate.read_state(cell)
    assert state["attempts"] == 2 and state["slurm_job_id"] == job.job_id  # type: ignore[attr-defined]
    assert slurm_field(slurm_cluster, job.job_id, "Restarts") == "1"  # type: ignore[attr-defined]
    assert executor.job_ids == [job.job_id]  # type: ignore[attr-defined]


@pytest.mark.slurm
def test_a_task_cancelled_before_it_starts_leaves_the_cell_pending(
    tmp_path: Path, slurm_cluster: LocalSlurmCluster
) -> None:
    cell = make_cell(tmp_path / "queued", "happo", 5, 300)
    # A second, unrelated job holding both CPUs keeps the cell's task queued.
    blocker = slurm_cluster.run(
        "sbatch", "--parsable", "--cpus-per-task=2", "--output=/dev/null", "--wrap=sleep 60"
    ).stdout.strip()
    try:
        wait_until(lambda: task_states([blocker])[blocker] == "RUNNING", "the blocking job to start")
        executor = slurm_executor()
        (job,) = executor.map_cells([cell])
        slurm_cluster.run("scancel", job.job_id)  # type: ignore[attr-defined]
        wait_until(lambda: job.done(), "the queued task to be cancelled")
        assert job.state == CANCELLED and job.result() == "cancelled"
        state = runstate.read_state(cell)
        assert state["status"] == "pending" and state["attempts"] == 0
        assert refresh_cells([cell]) == {cell.name: "CANCELLED"}
    finally:
        subprocess.run(["scancel", blocker], env={**os.environ, **slurm_cluster.env}, check=False)


@pytest.mark.slurm
@pytest.mark.slow
def test_time_limit_signals_the_task_which_is_requeued_and_resumes(
    tmp_path: Path, slurm_cluster: LocalSlurmCluster
) -> None:
    """A real time limit of 1 minute: Slurm sends SIGUSR2 at its first time-limit check 30 s or more in."""
    # A budget no machine finishes within the limit; the test stops the cell once it has resumed.
    cell = make_cell(tmp_path / "timelimit", "happo", 6, 200_000)
    executor = slurm_executor(time_limit_min=1, max_requeues=5)
    (job,) = executor.map_cells([cell])
    job_id = job.job_id  # type: ignore[attr-defined]
    try:
        wait_until(lambda: runstate.read_state(cell)["attempts"] == 2, "the requeued attempt", timeout_s=120)
        # On a loaded machine the first attempt may be signalled before it logged anything.
        progress = runstate.read_progress(cell)
        before = (progress or {}).get("iteration") or 0
        wait_for_iteration(cell, before + 2, timeout_s=60)
    finally:
        slurm_cluster.run("scancel", job_id)
    wait_until(lambda: job.done(), "the cancelled task to end")
    assert slurm_field(slurm_cluster, job_id, "Restarts") == "1"
    stderr = (tmp_path / "timelimit" / SUBMITIT_DIR / job_id / f"{job_id}_0_log.err").read_text()
    assert "Caught signal SIGUSR2" in stderr and "timed-out" in stderr
    iterations = [r["iteration"] for r in read_run(cell / runstate.LOG_FILE).records["iteration"]]
    assert iterations == list(range(len(iterations))) and len(iterations) >= before + 2
    assert executor.job_ids == [job_id]


def crash_hard(cfg: object, run_dir: Path, sink: object, on_progress: object) -> dict:
    """A trainer whose process dies outright, as on a segfault or the kernel's OOM killer."""
    os.kill(os.getpid(), signal.SIGKILL)
    raise AssertionError("unreachable")


@pytest.mark.slurm
def test_a_task_that_dies_outside_the_runner_marks_its_cell_failed_with_the_reason(
    tmp_path: Path, slurm_cluster: LocalSlurmCluster, monkeypatch: pytest.MonkeyPatch
) -> None:
    cell = make_cell(tmp_path / "crash", "happo", 7, 300)
    # The task unpickles crash_hard from this module: put it on the task's path (sbatch exports the env).
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")])
    )
    settings = ExecutorSettings(slurm=SlurmSettings(time_limit_min=10))
    executor = SlurmExecutor(settings, train_fn=crash_hard, poll_seconds=0.5)
    (job,) = executor.map_cells([cell])
    assert executor.wait([job]) == {cell.name: "failed"}
    state = runstate.read_state(cell)
    assert state["status"] == "failed" and state["slurm_state"] == "FAILED"
    assert state["error_tail"].startswith(f"slurm job {job.job_id} ended FAILED")  # type: ignore[attr-defined]
    assert "task 0: Killed" in state["error_tail"] or "signal 9" in state["error_tail"], state["error_tail"]


@pytest.mark.slurm
def test_a_cell_held_by_another_process_is_not_run_by_slurm(
    tmp_path: Path, slurm_cluster: LocalSlurmCluster
) -> None:
    held_cell = make_cell(tmp_path / "held", "happo", 8, 300)
    free_cell = make_cell(tmp_path / "held", "happo", 9, 300)
    executor = slurm_executor()
    with runstate.holding_lock(held_cell) as held:  # e.g. a local sweep over the same results runs it now
        assert held
        held_job, free_job = executor.map_cells([held_cell, free_cell])
        assert held_job.result() == "locked"
    state = runstate.read_state(held_cell)
    assert "slurm_job_id" not in state and state["status"] == "pending"
    held_task, free_task = executor.job_ids
    assert runstate.read_state(free_cell)["slurm_job_id"] == free_task == free_job.job_id  # type: ignore[attr-defined]
    wait_until(
        lambda: task_states([held_task])[held_task] in ("CANCELLED", VANISHED), "the unrecorded task's cancel"
    )
    # The other task of the array was released from its hold.
    reason = slurm_cluster.run("squeue", "--array", "--noheader", "--format=%r", f"--jobs={free_task}").stdout
    assert "JobHeldUser" not in reason
    slurm_cluster.run("scancel", free_task)
