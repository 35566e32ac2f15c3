"""Run one cell of a sweep to completion: `run_cell(cell_dir) -> final status`.

Every executor (in-process, local workers, Slurm) ends up here, so the rules live in one place:
- the cell's flock is held for the whole run; a cell locked by another live process is skipped;
- a done cell is never run again; a "running" cell with no lock holder resumes from its checkpoint
  (madpo.train.train_run resumes from run_dir/checkpoint.pt and trims the log to match);
- the state says done only after the log is closed and flushed, and every state write is atomic;
- an exception marks the cell failed with the tail of its traceback; an interrupt (KeyboardInterrupt,
  SystemExit from a signal handler) leaves it "running", which reads as interrupted once the lock is
  released, so the next sweep resumes it;
- a cell runs the config its id names: config.yaml (or what madpo.config.upgrade_config makes of an
  older layout of it) must hash to the id, else the cell is refused (failed, with one line saying so);
  train_run checks the checkpoint against that config;
- a full or read-only file system (runstate.DISK_ERRORS) raises runstate.DiskFullError with one line
  naming the file; the temporary files are gone, the last checkpoint and state are kept, and the cell
  reads as interrupted.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from harness import runstate
from harness.csvlog import with_csv
from harness.tensorboard import with_tensorboard
from harness.wandb_log import with_wandb
from madpo.sink import MetricSink

TrainFn = Callable[[DictConfig, Path, MetricSink, "Callable[[dict], None] | None"], dict]
SinkFactory = Callable[[Path, float], MetricSink]

# Returned (besides runstate.STATUSES) when another live process holds the cell.
LOCKED = "locked"

ERROR_TAIL_LINES = 25
ERROR_TAIL_CHARS = 4000


def error_tail(text: str) -> str:
    """The last lines of a traceback, short enough for state.json and a terminal."""
    tail = "\n".join(text.rstrip().splitlines()[-ERROR_TAIL_LINES:])
    return tail[-ERROR_TAIL_CHARS:]


class _CellSink:
    """Wraps the run log: adds the "cell" metadata when the run begins, makes close() idempotent
    (whichever of the trainer and the runner closes it first), and times the logging, so the harness's
    overhead can be accounted for (state.json "timing", make bench-sweep)."""

    def __init__(self, inner: MetricSink, cell_metadata: dict[str, str]) -> None:
        self.inner = inner
        self.cell_metadata = cell_metadata
        self.closed = False
        self.seconds = 0.0

    def _timed(self, fn: Callable[..., None], *args: Any) -> None:
        t0 = time.perf_counter()
        try:
            fn(*args)
        finally:
            self.seconds += time.perf_counter() - t0

    def begin(self, start_iteration: int) -> None:
        self._timed(self.inner.begin, start_iteration)
        self._timed(self.inner.set_metadata, "cell", self.cell_metadata)

    def write(self, topic: str, record: dict[str, Any]) -> None:
        self._timed(self.inner.write, topic, record)

    def set_metadata(self, name: str, data: dict[str, str]) -> None:
        self._timed(self.inner.set_metadata, name, data)

    def flush(self) -> None:
        self._timed(self.inner.flush)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._timed(self.inner.close)


class ProgressWriter:
    """The trainer's on_progress callback: keeps <cell_dir>/progress.json at the latest iteration."""

    def __init__(self, cell_dir: Path, total_steps: int) -> None:
        self.path = cell_dir / runstate.PROGRESS_FILE
        self.total_steps = total_steps
        self.seconds = 0.0

    def __call__(self, record: dict[str, Any]) -> None:
        t0 = time.perf_counter()
        progress = {"total_steps": self.total_steps, "time": time.time()}
        for key in (
            "iteration",
            "iterations",
            "env_steps",
            "total_steps",
            "steps_per_s",
            "episode_return",
            "wall_time",
        ):
            value = record.get(key, progress.get(key))
            if isinstance(value, float) and not math.isfinite(value):
                value = None
            progress[key] = value
        runstate.write_json_atomic(self.path, progress, durable=False)
        self.seconds += time.perf_counter() - t0


def _default_train_fn() -> TrainFn:
    from madpo.train import train_run

    return train_run


def _default_sink_factory() -> SinkFactory:
    from harness.runlog import McapSink

    return lambda path, flush_seconds: McapSink(path, flush_seconds=flush_seconds)


def _jsonable(summary: Any) -> Any:
    try:
        return json.loads(json.dumps(summary, default=str, allow_nan=False))
    except (TypeError, ValueError):
        return None


def run_cell(
    cell_dir: Path,
    train_fn: TrainFn | None = None,
    sink_factory: SinkFactory | None = None,
    tensorboard: bool = False,
    wandb: bool = False,
) -> str:
    """Run the cell in `cell_dir` to completion and return its final status.

    Returns "done" or "failed", or LOCKED without touching anything when another process holds the cell.
    `train_fn` and `sink_factory` default to madpo.train.train_run and harness.runlog.McapSink; tests
    inject fakes to exercise the mechanics quickly. `tensorboard`: also write TensorBoard events into
    <cell_dir>/tensorboard/ as the run goes (`madpo sweep --tensorboard`). `wandb`: also log the cell to
    one W&B run named by its cell id and grouped by its sweep (`madpo sweep --wandb`, harness.wandb_log).
    """
    cell_dir = Path(cell_dir)
    lock = runstate.CellLock(cell_dir)
    cell_start = time.perf_counter()
    try:
        if not lock.acquire():
            return LOCKED
        return _run_locked(cell_dir, train_fn, sink_factory, tensorboard, wandb, cell_start)
    except OSError as exc:
        if runstate.is_disk_error(exc):
            raise runstate.DiskFullError(runstate.disk_error_line(exc, cell_dir)) from None
        raise
    finally:
        lock.release()


def _run_locked(
    cell_dir: Path,
    train_fn: TrainFn | None,
    sink_factory: SinkFactory | None,
    tensorboard: bool,
    wandb: bool,
    cell_start: float,
) -> str:
    # Read the state only with the lock held: another process may have just finished the cell.
    state = runstate.read_state(cell_dir)
    if state["status"] in ("done", "failed"):
        return state["status"]
    from madpo.config import upgrade_config  # the learning stack loads in the worker, not at import

    mismatch = config_mismatch(cell_dir, state)
    if mismatch is not None:
        runstate.update_state(cell_dir, status="failed", finished=runstate.now(), error_tail=mismatch)
        return "failed"
    # upgrade_config: a cell written under an older layout of the config tree runs as it was.
    cfg = upgrade_config(OmegaConf.load(cell_dir / runstate.CONFIG_FILE))
    OmegaConf.set_readonly(cfg, True)
    state = runstate.update_state(
        cell_dir,
        status="running",
        attempts=int(state.get("attempts") or 0) + 1,
        started=runstate.now(),
        finished=None,
        error_tail=None,
        git_commit=runstate.git_commit(),
        host=socket.gethostname(),
        pid=os.getpid(),
    )
    runstate.record_plugins(cell_dir)  # for madpo eval, which a config.yaml alone cannot tell
    train = train_fn or _default_train_fn()
    make_sink = sink_factory or _default_sink_factory()
    cell_metadata = {
        key: str(state[key]) for key in ("sweep", "cell_id", "algo", "env", "seed") if key in state
    }
    cell_metadata["overrides"] = json.dumps(state.get("overrides", {}), sort_keys=True)
    log_sink = make_sink(cell_dir / runstate.LOG_FILE, float(cfg.log.flush_seconds))
    steps_per_iteration = int(cfg.train.n_envs) * int(cfg.train.rollout_steps)
    views = with_tensorboard(with_csv(log_sink, cell_dir), cell_dir, steps_per_iteration, live=tensorboard)
    # The W&B run takes its name and group from the "cell" metadata _CellSink sends when the run begins.
    sink = _CellSink(with_wandb(views, cell_dir, live=wandb), cell_metadata)
    progress = ProgressWriter(cell_dir, int(cfg.budget.total_steps))
    try:
        train_start = time.perf_counter()
        summary = train(cfg, cell_dir, sink, progress)
        train_seconds = time.perf_counter() - train_start
        log_seconds_in_train = sink.seconds  # the close below is counted in cell - train
        sink.close()
    except OSError as exc:
        _close_quietly(sink)
        if runstate.is_disk_error(exc):
            raise  # run_cell says it in one line; the state stays "running": interrupted, resumable
        _record_failure(cell_dir)
        return "failed"
    except Exception:
        _close_quietly(sink)
        _record_failure(cell_dir)
        return "failed"
    except BaseException:
        # Interrupted: keep what was logged; "running" without a lock holder reads as interrupted.
        _close_quietly(sink)
        raise
    # Seconds of this attempt: all of run_cell, inside train_fn, and the harness's parts inside train_fn
    # (log writes and flushes, progress files), so harness time = cell - train + log + progress.
    timing = {
        "cell_seconds": time.perf_counter() - cell_start,
        "train_seconds": train_seconds,
        "log_seconds": log_seconds_in_train,
        "progress_seconds": progress.seconds,
    }
    runstate.update_state(
        cell_dir, status="done", finished=runstate.now(), summary=_jsonable(summary), timing=timing
    )
    return "done"


def _record_failure(cell_dir: Path) -> None:
    """Mark the cell failed with the tail of the traceback being handled."""
    tail = error_tail(traceback.format_exc())
    runstate.update_state(cell_dir, status="failed", finished=runstate.now(), error_tail=tail)


def config_mismatch(cell_dir: Path, state: dict[str, Any]) -> str | None:
    """None when the cell's config.yaml is the config its id names, else one line saying why not.

    The id's hash is of the resolved config's YAML (runstate.cell_id); a config written under an older
    layout of the config tree counts when madpo.config.upgrade_config makes it the id's config. An id
    without a hash (not made by runstate.cell_id) is not checked.
    """
    from madpo.config import to_yaml, upgrade_config

    cell_id = str(state.get("cell_id") or cell_dir.name)
    _, _, digest = cell_id.rpartition("_")
    if len(digest) != runstate.ID_HASH_CHARS or any(c not in "0123456789abcdef" for c in digest):
        return None
    path = cell_dir / runstate.CONFIG_FILE
    version = state.get("madpo_version")
    try:
        text = path.read_text()
        if runstate.config_digest(text, version) == digest:
            return None
        upgraded = to_yaml(upgrade_config(OmegaConf.create(text)))
    except FileNotFoundError:
        return f"{path}: missing; the cell cannot run without the config its id names"
    except Exception as exc:  # noqa: BLE001 -- any parse error is the same refusal
        reason = " ".join(str(exc).split())[:160]
        return f"{path}: cannot be read as a config ({reason}); refusing to run the cell"
    if runstate.config_digest(upgraded, version) == digest:
        return None
    return (
        f"{path}: does not match the config hash in the cell id {cell_id} (edited by hand?); refusing to "
        "run it: restore it, or delete the cell directory so the sweep creates it again"
    )


def _close_quietly(sink: _CellSink) -> None:
    # The run's own error (or interrupt) is the one worth reporting.
    with contextlib.suppress(Exception):
        sink.close()


def mark_lost(cell_dir: Path, reason: str) -> bool:
    """Record that the process running a cell died without reporting (e.g. SIGKILL): status failed.

    Only done when no one holds the cell's lock and it is still "running"; returns whether it was marked.
    """
    lock = runstate.CellLock(cell_dir)
    if not lock.acquire(record_pid=False):
        return False
    try:
        state = runstate.read_state(cell_dir)
        if state["status"] != "running":
            return False
        runstate.update_state(cell_dir, status="failed", finished=runstate.now(), error_tail=reason)
        return True
    finally:
        lock.release()
