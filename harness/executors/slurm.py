"""The Slurm executor: a sweep's cells as one submitit job array, resumable across timeouts and preemption.

Each array task runs `harness.runner.run_cell(cell_dir)` inside a submitit `Checkpointable`. When Slurm
signals the end of the time limit or a preemption (SIGUSR2, sent `signal_delay_s` before the kill),
submitit requeues the same task; the runner's interrupt path keeps the cell "running" with its checkpoint
and log, so the requeued task resumes from <cell_dir>/checkpoint.pt instead of starting over.

Submission is race-free: the array is submitted held (`sbatch --hold`), every cell's state.json records
its task's job id while the cell's lock is held, and only then is the array released. The launcher may
exit right after; `madpo status` follows from state.json, and `refresh_cells` reconciles it with Slurm
(a task cancelled with scancel, killed for memory or lost with a node never reaches the runner's own
bookkeeping).

A cell is never submitted twice: done and failed cells are skipped (the sweep resets failed ones when asked
to rerun them), and a cell whose recorded task is still queued or running is followed, not resubmitted.
"""

from __future__ import annotations

import contextlib
import shutil
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import submitit
from submitit.slurm.slurm import SlurmJob

from harness import runner, runstate
from harness.executors import (
    CANCELLED,
    FINISHED,
    INTERRUPTED,
    PENDING,
    RUNNING,
    CellJob,
    Executor,
    ExecutorError,
    ExecutorSettings,
    SlurmSettings,
)
from harness.executors.local import SINGLE_THREAD_ENV, _stop_on_sigterm

SUBMITIT_DIR = ".submitit"  # under results/<sweep>/: sbatch scripts, pickles, each task's stdout/stderr
SIGNAL_DELAY_S = 120  # SIGUSR2 this long before the time limit: time to close the log and requeue
STATE_POLL_SECONDS = 5.0  # how often a waiting launcher asks Slurm about its tasks
SLURM_TIMEOUT_S = 60

# Slurm job states (sacct / squeue spelling), grouped by what they mean for a cell.
QUEUED_STATES = frozenset(
    {"PENDING", "REQUEUED", "REQUEUE_HOLD", "REQUEUE_FED", "RESV_DEL_HOLD", "SUSPENDED"}
)
ACTIVE_STATES = frozenset({"RUNNING", "COMPLETING", "CONFIGURING", "RESIZING", "SIGNALING", "STAGE_OUT"})
VANISHED = "VANISHED"  # known to neither squeue nor sacct (see task_states)
# The task ended and the runner could not record why. Stopped from outside (cancelled, preempted, its node
# lost, killed at the time limit without a requeue): the cell stays resumable from its checkpoint...
RESUMABLE_END_STATES = frozenset(
    {"CANCELLED", "NODE_FAIL", "PREEMPTED", "BOOT_FAIL", "DEADLINE", "TIMEOUT", VANISHED}
)
# ...or its process died (out of memory, a crash outside the runner): the cell is marked failed.
FAILED_END_STATES = frozenset({"FAILED", "OUT_OF_MEMORY"})


def _base_state(state: str) -> str:
    """sacct writes "CANCELLED by 0"; keep the state's name."""
    return state.split()[0].upper() if state.strip() else "UNKNOWN"


class CellTask(submitit.helpers.Checkpointable):
    """What an array task runs: one cell. `checkpoint` (inherited) resubmits the same call on SIGUSR2,
    which is all a requeue needs, since the training state lives in the cell's own checkpoint.pt."""

    def __init__(
        self,
        train_fn: runner.TrainFn | None = None,
        sink_factory: runner.SinkFactory | None = None,
        tensorboard: bool = False,
        wandb: bool = False,
    ) -> None:
        self.train_fn = train_fn
        self.sink_factory = sink_factory
        # pickled with the task, so a requeued task keeps them
        self.tensorboard = tensorboard
        self.wandb = wandb

    def __call__(self, cell_dir: str) -> str:
        # scancel and preemption send SIGTERM, which submitit only logs: stop through the runner's interrupt
        # path instead (log closed, cell left resumable) rather than be SIGKILLed KillWait seconds later.
        signal.signal(signal.SIGTERM, _stop_on_sigterm)
        # getattr: a task pickled before the W&B switch existed runs as it was submitted
        wandb = getattr(self, "wandb", False)
        return runner.run_cell(Path(cell_dir), self.train_fn, self.sink_factory, self.tensorboard, wandb)


def _run_slurm(command: list[str], timeout_s: float = SLURM_TIMEOUT_S) -> str:
    """Run a Slurm client command and return its stdout; ExecutorError (one line) when it fails."""
    try:
        result = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s)
    except FileNotFoundError:
        raise ExecutorError(f"`{command[0]}` not found: is this a Slurm login node?") from None
    except subprocess.TimeoutExpired:
        raise ExecutorError(f"`{' '.join(command)}` did not answer within {timeout_s:.0f} s") from None
    if result.returncode != 0:
        message = " ".join((result.stderr or result.stdout).split()) or "no output"
        raise ExecutorError(f"`{' '.join(command)}` failed (exit {result.returncode}): {message}")
    return result.stdout


def task_states(job_ids: Sequence[str]) -> dict[str, str]:
    """{job id: Slurm state} for array task ids like "12_3" (or plain job ids), every one of them answered.

    The controller (squeue) is asked first: it is current (a requeued task is PENDING there, REQUEUED in
    sacct) and knows a task the moment sbatch returns. Accounting (sacct) answers for tasks the controller
    has forgotten. A task neither knows is VANISHED: one cancelled before it ever started leaves no trace.
    """
    wanted = {str(j) for j in job_ids}
    if not wanted:
        return {}
    jobs = ",".join(sorted({j.split("_")[0] for j in wanted}))
    states: dict[str, str] = {}
    try:
        out = _run_slurm(
            ["squeue", "--array", "--noheader", "--states=all", "--format=%i|%T", f"--jobs={jobs}"]
        )
    except ExecutorError as exc:
        if "Invalid job id" not in str(exc):  # every one of them forgotten by the controller
            raise
        out = ""
    for line in out.splitlines():
        job_id, _, state = line.strip().partition("|")
        if job_id in wanted:
            states[job_id] = _base_state(state)
    if wanted - set(states):
        out = _run_slurm(
            ["sacct", "--allocations", "--noheader", "--parsable2", "--format=JobID,State", f"--jobs={jobs}"]
        )
        for line in out.splitlines():
            job_id, _, state = line.strip().partition("|")
            if job_id in wanted and job_id not in states:
                states[job_id] = _base_state(state)
    return {job_id: states.get(job_id, VANISHED) for job_id in wanted}


def _stderr_tail(state: dict[str, Any], lines: int = 12) -> str:
    path = state.get("slurm_stderr")
    if not path:
        return ""
    with contextlib.suppress(OSError):
        return runner.error_tail("\n".join(Path(path).read_text(errors="replace").splitlines()[-lines:]))
    return ""


def record_slurm_end(cell_dir: Path, job_id: str, slurm_state: str) -> str | None:
    """Record in state.json how a cell's Slurm task ended when the runner could not; return the cell's status,
    or None while a process still holds the cell's lock.

    Done only with the cell's lock free (a process still holding it is on its way out and records itself),
    and only for the task recorded in the cell (an older task's end means nothing now). A task cancelled,
    preempted, timed out or lost with its node leaves the cell resumable; one whose process died (out of
    memory, a crash outside the runner) marks it failed with the tail of its stderr.
    """
    with runstate.holding_lock(cell_dir) as held:
        state = runstate.read_state(cell_dir)
        if not held:
            return None
        if str(state.get("slurm_job_id")) != job_id or state["status"] in ("done", "failed"):
            return state["status"]
        if state.get("slurm_state") == slurm_state:
            return state["status"]
        changes: dict[str, Any] = {"slurm_state": slurm_state}
        if slurm_state in FAILED_END_STATES:
            tail = _stderr_tail(state)
            changes.update(
                status="failed",
                finished=runstate.now(),
                error_tail=f"slurm job {job_id} ended {slurm_state}" + (f"\n{tail}" if tail else ""),
            )
        return str(runstate.update_state(cell_dir, **changes)["status"])


def _refresh(cell_dirs: Sequence[Path]) -> dict[Path, str]:
    """Ask Slurm once about every unfinished cell's recorded task, record the ends; {cell_dir: state}."""
    tracked = runstate.slurm_tasks(cell_dirs)
    states = task_states(sorted(tracked))
    for job_id, slurm_state in states.items():
        if slurm_state in RESUMABLE_END_STATES | FAILED_END_STATES:
            record_slurm_end(tracked[job_id], job_id, slurm_state)
    return {tracked[job_id]: slurm_state for job_id, slurm_state in states.items()}


def refresh_cells(cell_dirs: Sequence[Path]) -> dict[str, str]:
    """Bring the state.json of cells submitted to Slurm up to date with Slurm; {cell_id: Slurm state}.

    For `madpo status` and a waiting launcher: one squeue (and sacct) call for every recorded task the
    runner has not finished, recording the tasks that ended without reporting (see `record_slurm_end`).
    """
    return {cell_dir.name: state for cell_dir, state in _refresh([Path(d) for d in cell_dirs]).items()}


class _StateCache:
    """One `task_states` query per `poll_seconds` for all of an executor's tasks, not one per job per tick."""

    def __init__(self, poll_seconds: float) -> None:
        self.poll_seconds = poll_seconds
        self.job_ids: set[str] = set()
        self.states: dict[str, str] = {}
        self._checked = float("-inf")

    def get(self, job_id: str) -> str:
        self.job_ids.add(job_id)
        if job_id not in self.states or time.monotonic() - self._checked > self.poll_seconds:
            self.refresh()
        return self.states.get(job_id, "PENDING")

    def refresh(self) -> None:
        # Only COMPLETED is final: a cancelled or preempted task may still be requeued by Slurm.
        self.states.update(task_states([j for j in self.job_ids if self.states.get(j) != "COMPLETED"]))
        self._checked = time.monotonic()


class SlurmCellJob(CellJob):
    """One cell's array task: its state comes from squeue and sacct, its result from the task's pickle."""

    def __init__(self, cell_dir: Path, job: SlurmJob[str], cache: _StateCache) -> None:
        super().__init__(cell_dir)
        self.job = job
        self._cache = cache

    @property
    def job_id(self) -> str:
        return str(self.job.job_id)

    @property
    def slurm_state(self) -> str:
        return self._cache.get(self.job_id)

    @property
    def state(self) -> str:
        slurm_state = self.slurm_state
        if slurm_state == "COMPLETED" or self.job.paths.result_pickle.exists():
            return FINISHED
        if slurm_state in QUEUED_STATES:
            return PENDING
        if slurm_state in ACTIVE_STATES:
            return RUNNING
        if slurm_state in RESUMABLE_END_STATES | FAILED_END_STATES:
            status = record_slurm_end(self.cell_dir, self.job_id, slurm_state)
            if status is None:  # the lock is still held: the task's process is on its way out
                return RUNNING
            never_started = status == "pending" and slurm_state in ("CANCELLED", VANISHED)
            return CANCELLED if never_started else INTERRUPTED
        return PENDING  # a state of Slurm's own (SPECIAL_EXIT, REVOKED, ...): the task is still its business

    def result(self) -> str:
        while not self.done():
            time.sleep(1.0)
        state = self.state
        if state == FINISHED:
            try:
                return str(self.job.result())
            except submitit.core.utils.UncompletedJobError:  # the task died outside run_cell
                record_slurm_end(self.cell_dir, self.job_id, "FAILED")
                return str(runstate.read_state(self.cell_dir)["status"])
        status = str(runstate.read_state(self.cell_dir)["status"])
        if status in ("done", "failed"):  # e.g. finished by another process while this task was cancelled
            return status
        return "cancelled" if state == CANCELLED else "interrupted"

    def cancel(self) -> None:
        _run_slurm(["scancel", self.job_id])


class _SettledJob(CellJob):
    """A cell not run by Slurm: already done or failed, or held by another process (runner.LOCKED)."""

    def __init__(self, cell_dir: Path, status: str) -> None:
        super().__init__(cell_dir)
        self._status = status

    @property
    def state(self) -> str:
        return FINISHED

    def result(self) -> str:
        return self._status

    def cancel(self) -> None:
        pass


class SlurmExecutor(Executor):
    """Submits cells as submitit job arrays; tasks outlive the launcher (`detached`)."""

    name = "slurm"
    detached = True

    def __init__(
        self,
        settings: ExecutorSettings | None = None,
        train_fn: runner.TrainFn | None = None,
        sink_factory: runner.SinkFactory | None = None,
        tensorboard: bool = False,
        wandb: bool = False,
        poll_seconds: float = STATE_POLL_SECONDS,
    ) -> None:
        self.settings = (settings or ExecutorSettings()).slurm
        _check_settings(self.settings)
        # Fail here, before the sweep prepares anything, rather than at the first submission.
        missing = [
            command for command in ("sbatch", "srun", "squeue", "sacct") if shutil.which(command) is None
        ]
        if missing:
            raise ExecutorError(
                f"the slurm executor needs Slurm's {', '.join(missing)} on PATH (is this a Slurm login node?)"
            )
        try:
            _run_slurm(["scontrol", "ping"])  # sbatch alone would fail later, inside the first submission
        except ExecutorError as exc:
            raise ExecutorError(f"the slurm executor cannot reach a Slurm controller: {exc}") from None
        if self.settings.partition:
            try:
                _run_slurm(["scontrol", "show", "partition", self.settings.partition])
            except ExecutorError as exc:
                partition = self.settings.partition
                raise ExecutorError(
                    f"executor.slurm.partition={partition!r}: not usable here ({exc})"
                ) from None
        self.task = CellTask(train_fn, sink_factory, tensorboard, wandb)
        self._cache = _StateCache(poll_seconds)
        self.job_ids: list[str] = []  # every array task submitted by this executor, in order

    def _submitit_executor(self, sweep_dir: Path) -> submitit.SlurmExecutor:
        s = self.settings
        try:
            executor = submitit.SlurmExecutor(
                folder=sweep_dir / SUBMITIT_DIR / "%j", max_num_timeout=s.max_requeues
            )
        except RuntimeError as exc:  # submitit's "Could not detect srun"
            raise ExecutorError(f"the slurm executor needs a Slurm cluster: {exc}") from None
        threads = " ".join(f"{key}={s.cpus_per_task}" for key in SINGLE_THREAD_ENV)
        parameters: dict[str, Any] = {
            "job_name": f"madpo-{sweep_dir.name}",
            "time": s.time_limit_min,
            "cpus_per_task": s.cpus_per_task,
            "ntasks_per_node": 1,
            "array_parallelism": s.array_parallelism,
            # Never longer than half the time limit, so a short limit still leaves time to run.
            "signal_delay_s": min(SIGNAL_DELAY_S, s.time_limit_min * 30),
            "setup": [f"export {threads}"],
            # Held until every cell has recorded its task id (see the module docstring).
            "additional_parameters": {**s.additional, "hold": True},
        }
        if s.partition:
            parameters["partition"] = s.partition
        if s.mem_gb is not None:
            parameters["mem"] = f"{max(1, round(s.mem_gb * 1024))}M"
        try:
            executor.update_parameters(**parameters)
        except ValueError as exc:
            raise ExecutorError(f"executor.slurm: {' '.join(str(exc).split())}") from None
        return executor

    def map_cells(self, cell_dirs: Sequence[Path]) -> list[CellJob]:
        cell_dirs = [Path(d) for d in cell_dirs]
        jobs: dict[Path, CellJob] = {}
        to_submit: list[Path] = []
        slurm_states = _refresh(cell_dirs)
        for cell_dir in cell_dirs:
            state = runstate.read_state(cell_dir)
            if state["status"] in ("done", "failed"):
                jobs[cell_dir] = _SettledJob(cell_dir, state["status"])
            elif slurm_states.get(cell_dir) in QUEUED_STATES | ACTIVE_STATES:
                # Already queued or running: follow that task, never submit a cell twice.
                jobs[cell_dir] = self._follow(cell_dir, str(state["slurm_job_id"]))
            else:
                to_submit.append(cell_dir)
        for sweep_dir in sorted({d.parent for d in to_submit}):
            group = [d for d in to_submit if d.parent == sweep_dir]
            for cell_dir, job in zip(group, self._submit_array(sweep_dir, group), strict=True):
                jobs[cell_dir] = job
        return [jobs[d] for d in cell_dirs]

    def _follow(self, cell_dir: Path, job_id: str) -> SlurmCellJob:
        folder = cell_dir.parent / SUBMITIT_DIR / "%j"
        return SlurmCellJob(cell_dir, SlurmJob(folder=folder, job_id=job_id), self._cache)

    def _submit_array(self, sweep_dir: Path, cell_dirs: list[Path]) -> list[CellJob]:
        executor = self._submitit_executor(sweep_dir)
        try:
            submitted = executor.map_array(self.task, [str(d) for d in cell_dirs])
        except (
            OSError,
            submitit.core.utils.UncompletedJobError,
            submitit.core.utils.FailedSubmissionError,
        ) as exc:
            message = " ".join(str(exc).split()) or type(exc).__name__
            raise ExecutorError(f"sbatch refused the array for {sweep_dir}: {message}") from None
        array_id = str(submitted[0].job_id).split("_")[0]
        jobs: list[CellJob] = []
        try:
            for cell_dir, job in zip(cell_dirs, submitted, strict=True):
                if _record_submission(cell_dir, job):
                    jobs.append(SlurmCellJob(cell_dir, job, self._cache))
                else:
                    # Another process runs this cell right now (a local sweep): its task must not run.
                    _run_slurm(["scancel", str(job.job_id)])
                    jobs.append(_SettledJob(cell_dir, runner.LOCKED))
            recorded = [job.job_id for job in jobs if isinstance(job, SlurmCellJob)]
            if len(recorded) == len(submitted):
                _run_slurm(["scontrol", "release", array_id])
            elif recorded:
                _run_slurm(["scontrol", "release", ",".join(recorded)])
        except BaseException:
            # Nothing of this array may run half-recorded; the cells stay as they were (pending or resumable).
            with contextlib.suppress(ExecutorError):
                _run_slurm(["scancel", array_id])
            raise
        self.job_ids.extend(str(job.job_id) for job in submitted)
        return jobs

    def wait(
        self,
        jobs: Sequence[CellJob],
        on_tick: Callable[[], None] | None = None,
        tick_seconds: float = 1.0,
    ) -> dict[str, str]:
        return super().wait(jobs, on_tick, max(tick_seconds, 1.0))

    def shutdown(self) -> None:
        """Nothing to stop: the tasks belong to the cluster and outlive the launcher (scancel stops them)."""


def _record_submission(cell_dir: Path, job: SlurmJob[str]) -> bool:
    """Write the task's job id and log paths into state.json under the cell's lock; False if it is held."""
    with runstate.holding_lock(cell_dir) as held:
        if not held:
            return False
        runstate.update_state(
            cell_dir,
            slurm_job_id=str(job.job_id),
            slurm_state="PENDING",
            slurm_submitted=runstate.now(),
            slurm_stdout=str(job.paths.stdout),
            slurm_stderr=str(job.paths.stderr),
        )
    return True


def _check_settings(s: SlurmSettings) -> None:
    """One-line errors for settings sbatch would reject late or submitit would misread."""
    for name in ("time_limit_min", "array_parallelism", "cpus_per_task"):
        value = getattr(s, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ExecutorError(f"executor.slurm.{name}={value!r}: must be a positive integer")
    if not isinstance(s.max_requeues, int) or isinstance(s.max_requeues, bool) or s.max_requeues < 0:
        raise ExecutorError(f"executor.slurm.max_requeues={s.max_requeues!r}: must be an integer >= 0")
    if s.mem_gb is not None and (
        isinstance(s.mem_gb, bool) or not isinstance(s.mem_gb, int | float) or s.mem_gb <= 0
    ):
        raise ExecutorError(f"executor.slurm.mem_gb={s.mem_gb!r}: must be a positive number of GB")
    if s.partition is not None and (not isinstance(s.partition, str) or not s.partition.strip()):
        raise ExecutorError(f"executor.slurm.partition={s.partition!r}: must be a partition name")
    if not isinstance(s.additional, dict):
        raise ExecutorError("executor.slurm.additional: must be a mapping of sbatch options to strings")
    for option, value in s.additional.items():
        if not isinstance(option, str) or not isinstance(value, str):
            raise ExecutorError(
                f"executor.slurm.additional.{str(option)[:80]}: an sbatch option and its value must be "
                f"strings, got {type(value).__name__}"
            )
    if "hold" in s.additional:
        raise ExecutorError("executor.slurm.additional: 'hold' is set by madpo itself")
