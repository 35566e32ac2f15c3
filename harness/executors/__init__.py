"""Executors run sweep cells. The interface is shaped like submitit's: submit cells, get jobs with
`state` / `done()` / `result()` / `cancel()`, wait for them.

A job runs `harness.runner.run_cell(cell_dir)` somewhere (this process, a local worker process, a
Slurm array task) and its result is the cell's final status ("done", "failed", or runner.LOCKED when
another process holds the cell). Everything that matters survives on disk in the cell directory, so
an executor may lose its jobs (Ctrl-C, a killed launcher) without losing work.

Backends: "inprocess" (tests, debugging), "local" (worker processes, harness/executors/local.py) and
"slurm" (submitit, harness/executors/slurm.py). `make_executor(name, settings)` builds one.
"""

from __future__ import annotations

import importlib
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from harness import runner

# Job states, as submitit spells them.
PENDING = "PENDING"
RUNNING = "RUNNING"
FINISHED = "FINISHED"  # run_cell returned; result() is the cell's status
INTERRUPTED = "INTERRUPTED"  # stopped before the cell finished (Ctrl-C, cancel); the cell is resumable
CANCELLED = "CANCELLED"  # cancelled before it started


class ExecutorError(RuntimeError):
    """An executor cannot be built or cannot run (bad settings, missing backend); one line."""


@dataclass(frozen=True)
class SlurmSettings:
    """The `executor.slurm` section of a sweep file (used by harness/executors/slurm.py)."""

    partition: str | None = None
    time_limit_min: int = 60  # per array task; a task that times out is requeued and resumes
    array_parallelism: int = 32  # most array tasks running at once
    cpus_per_task: int = 1
    mem_gb: float | None = None
    max_requeues: int = 3
    additional: dict[str, str] = field(default_factory=dict)  # extra sbatch options, verbatim


@dataclass(frozen=True)
class ExecutorSettings:
    """The `executor` section of a sweep file; the CLI's --workers overrides `workers`."""

    workers: int | None = None  # local worker processes; None: os.cpu_count()
    slurm: SlurmSettings = field(default_factory=SlurmSettings)


class CellJob(ABC):
    """One cell submitted to an executor."""

    def __init__(self, cell_dir: Path) -> None:
        self.cell_dir = Path(cell_dir)

    @property
    def cell_id(self) -> str:
        return self.cell_dir.name

    @property
    @abstractmethod
    def state(self) -> str:
        """PENDING, RUNNING, FINISHED, INTERRUPTED or CANCELLED."""

    def done(self) -> bool:
        return self.state in (FINISHED, INTERRUPTED, CANCELLED)

    @abstractmethod
    def result(self) -> str:
        """Block until the job ends; the cell's final status, or "interrupted"/"cancelled"."""

    @abstractmethod
    def cancel(self) -> None:
        """Stop the job; a running cell is left resumable."""


class Executor(ABC):
    """Runs cells. Subclasses implement `map_cells` (and usually `wait` and `shutdown`)."""

    name = "base"
    # True when jobs outlive the launching process (Slurm): the launcher may exit after submitting.
    detached = False

    @abstractmethod
    def map_cells(self, cell_dirs: Sequence[Path]) -> list[CellJob]:
        """Submit cells (like submitit's map_array) and return one job per cell, in order."""

    def submit(self, cell_dir: Path) -> CellJob:
        return self.map_cells([cell_dir])[0]

    def wait(
        self,
        jobs: Sequence[CellJob],
        on_tick: Callable[[], None] | None = None,
        tick_seconds: float = 1.0,
    ) -> dict[str, str]:
        """Block until every job is done, calling `on_tick` about every `tick_seconds` (live view).

        Returns {cell_id: result}. KeyboardInterrupt propagates; call shutdown() to stop the jobs.
        """
        while not all(job.done() for job in jobs):
            if on_tick is not None:
                on_tick()
            time.sleep(tick_seconds)
        if on_tick is not None:
            on_tick()
        return {job.cell_id: job.result() for job in jobs}

    def shutdown(self) -> None:  # noqa: B027 -- executors without resources need nothing here
        """Stop whatever still runs, leaving cells resumable. Safe to call more than once."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.shutdown()


class _InProcessJob(CellJob):
    def __init__(self, cell_dir: Path, executor: InProcessExecutor) -> None:
        super().__init__(cell_dir)
        self._executor = executor
        self._state = PENDING
        self._result: str | None = None

    @property
    def state(self) -> str:
        return self._state

    def run(self) -> None:
        if self._state != PENDING:
            return
        self._state = RUNNING
        from harness import runner  # the learning code's imports, only where a cell runs

        try:
            executor = self._executor
            self._result = runner.run_cell(
                self.cell_dir, executor.train_fn, executor.sink_factory, executor.tensorboard, executor.wandb
            )
        except BaseException:
            self._state, self._result = INTERRUPTED, "interrupted"
            raise
        self._state = FINISHED

    def result(self) -> str:
        self.run()
        assert self._result is not None
        return self._result

    def cancel(self) -> None:
        if self._state == PENDING:
            self._state, self._result = CANCELLED, "cancelled"


class InProcessExecutor(Executor):
    """Runs cells one after another in the calling process when they are waited on (tests, debugging)."""

    name = "inprocess"

    def __init__(
        self,
        settings: ExecutorSettings | None = None,
        train_fn: runner.TrainFn | None = None,
        sink_factory: runner.SinkFactory | None = None,
        tensorboard: bool = False,
        wandb: bool = False,
    ) -> None:
        self.train_fn = train_fn
        self.sink_factory = sink_factory
        self.tensorboard = tensorboard
        self.wandb = wandb

    def map_cells(self, cell_dirs: Sequence[Path]) -> list[CellJob]:
        return [_InProcessJob(Path(d), self) for d in cell_dirs]

    def wait(
        self,
        jobs: Sequence[CellJob],
        on_tick: Callable[[], None] | None = None,
        tick_seconds: float = 1.0,
    ) -> dict[str, str]:
        from harness.runstate import RunStateError

        for job in jobs:
            if on_tick is not None:
                on_tick()
            if isinstance(job, _InProcessJob):
                try:
                    job.run()
                except RunStateError as exc:  # a full disk, a linked cell directory: one line
                    raise ExecutorError(str(exc)) from None
        return super().wait(jobs, on_tick, tick_seconds)


# name -> "module:class"; backends are imported only when asked for (Slurm needs submitit).
EXECUTORS: dict[str, str] = {
    "inprocess": "harness.executors:InProcessExecutor",
    "local": "harness.executors.local:LocalExecutor",
    "slurm": "harness.executors.slurm:SlurmExecutor",
}


def make_executor(
    name: str,
    settings: ExecutorSettings | None = None,
    train_fn: runner.TrainFn | None = None,
    sink_factory: runner.SinkFactory | None = None,
    tensorboard: bool = False,
    wandb: bool = False,
) -> Executor:
    """Build the executor called `name`.

    Every backend's constructor takes (settings, train_fn=..., sink_factory=..., tensorboard=..., wandb=...);
    the two functions must be importable module-level functions (they are pickled to worker processes) or
    None for the real ones; `tensorboard` and `wandb` are handed to every cell's run_cell (live TensorBoard
    events; one W&B run per cell).
    """
    if name not in EXECUTORS:
        raise ExecutorError(f"unknown executor {name!r}; valid executors: {', '.join(EXECUTORS)}")
    module_name, class_name = EXECUTORS[name].split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise ExecutorError(f"executor {name!r} is not available: {exc}") from None
    cls = getattr(module, class_name)
    return cls(
        settings or ExecutorSettings(),
        train_fn=train_fn,
        sink_factory=sink_factory,
        tensorboard=tensorboard,
        wandb=wandb,
    )
