"""The local executor: N single-threaded worker processes on this machine, never more at once.

Workers are fresh interpreters (not forked) with OMP/MKL/OpenBLAS threads set to 1 before anything
imports torch, and each runs cells one after another, so their start-up cost is paid once per worker,
not per cell. A dispatcher thread hands each idle worker the next cell over its own socket, so it knows which
cell a worker holds: when a worker dies without answering (SIGKILL, OOM, segfault), that cell is
recorded as failed and a fresh worker takes the next one.

Stopping: `shutdown()` (Ctrl-C in the sweep command) sends SIGTERM to the workers; a worker turns it
into SystemExit, the runner keeps the cell's checkpoint and log and leaves its state "running", which
reads as interrupted once the worker's lock is gone, so the next sweep resumes it. Workers ignore
SIGINT so that a Ctrl-C reaching the whole process group is handled in one place, here.

A worker that answers "interrupted" (someone sent it SIGTERM) is on its way out: it gets no new cell,
and a cell handed to a worker that ends before starting it goes back to the queue. Workers die with
the sweep process (a parent-death signal on Linux, and EOF on their socket elsewhere), leaving their
cells resumable. A full disk, in a run or in the sweep's own state writes, stops the sweep with one
line (`wait()` raises ExecutorError); the dispatcher never leaves `wait()` waiting for a job it lost.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import multiprocessing.connection
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from harness import runner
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
)

SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
STOP_GRACE_SECONDS = 60.0  # how long a worker gets to leave its cell resumable before SIGKILL
TENSORBOARD_ARG = "tensorboard"  # a worker's 4th argument: its cells write TensorBoard events too ("": not)
WANDB_ARG = "wandb"  # a worker's 5th argument: its cells log to W&B too ("": not)
PARENT_ENV = "MADPO_WORKER_PARENT"  # the sweep process's pid, for a worker to notice it is gone
MAX_HANDOFFS = 3  # how often a cell goes back to the queue when its worker ends before starting it
DISK_FULL = "disk-full"  # a worker's answer when its cell stopped on a full or read-only file system
PR_SET_PDEATHSIG = 1


def _stop_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def function_ref(fn: Callable[..., Any] | None) -> str:
    """The "module:qualname" of a module-level function, for a worker process to import ("" for None)."""
    if fn is None:
        return ""
    ref = f"{fn.__module__}:{fn.__qualname__}"
    if "<" in fn.__qualname__ or resolve_function(ref) is not fn:
        raise ExecutorError(f"{ref}: worker functions must be importable module-level functions")
    return ref


def resolve_function(ref: str) -> Any:
    if not ref:
        return None
    module_name, _, qualname = ref.partition(":")
    target: Any = importlib.import_module(module_name)
    for part in qualname.split("."):
        target = getattr(target, part)
    return target


def _die_with_parent() -> None:
    """Ask for SIGTERM when the sweep process dies (Linux), and exit now if it is already gone."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    parent = os.environ.get(PARENT_ENV, "")
    if parent.isdigit() and os.getppid() != int(parent):
        raise SystemExit(0)  # the sweep died before the signal was asked for


def _answer(conn: multiprocessing.connection.Connection, message: tuple) -> bool:
    """Send an answer to the sweep process; False when it is gone (then the worker just ends)."""
    try:
        conn.send(message)
    except OSError:
        return False
    return True


def _worker_main(fd: int, train_ref: str, sink_ref: str, tensorboard: bool, wandb: bool = False) -> None:
    """A worker process: receive cell dirs, run each, answer (cell_dir, result, error)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _stop_on_sigterm)
    _die_with_parent()
    conn = multiprocessing.connection.Connection(fd)
    train_fn, sink_factory = resolve_function(train_ref), resolve_function(sink_ref)
    if "torch" in sys.modules:  # else OMP_NUM_THREADS=1 sets torch's threads when it is imported
        sys.modules["torch"].set_num_threads(1)
    while True:
        try:
            cell_dir = conn.recv()
        except (EOFError, OSError):
            return  # the sweep process is gone
        if cell_dir is None:
            return
        try:
            result = runner.run_cell(Path(cell_dir), train_fn, sink_factory, tensorboard, wandb)
            answer = (cell_dir, result, None)
        except SystemExit:
            _answer(conn, (cell_dir, "interrupted", None))
            return
        except runner.runstate.DiskFullError as exc:
            answer = (cell_dir, DISK_FULL, str(exc))
        except runner.runstate.RunStateError as exc:
            answer = (cell_dir, "failed", str(exc))  # a damaged state record, a linked directory: one line
        except Exception:
            # run_cell records failures of the run itself; this is a failure around it (e.g. bad state file).
            answer = (cell_dir, "failed", runner.error_tail(traceback.format_exc()))
        try:
            if not _answer(conn, answer):
                return  # the sweep process is gone; the cell's state says what happened
        except SystemExit:
            return


class _LocalJob(CellJob):
    def __init__(self, cell_dir: Path) -> None:
        super().__init__(cell_dir)
        self._state = PENDING
        self._result: str | None = None
        self.error: str | None = None  # a failure outside run_cell, e.g. the worker died
        self._finished = threading.Event()
        self.cancel_requested = False
        self.handoffs = 0  # times it went back to the queue unstarted (its worker ended first)

    @property
    def state(self) -> str:
        return self._state

    def _finish(self, state: str, result: str, error: str | None = None) -> None:
        self._state, self._result, self.error = state, result, error
        self._finished.set()

    def result(self) -> str:
        self._finished.wait()
        assert self._result is not None
        return self._result

    def cancel(self) -> None:
        # A pending job is dropped by the dispatcher; a running one is left to finish (cancel the
        # whole executor with shutdown() to stop running cells).
        self.cancel_requested = True


class _Worker:
    def __init__(self, process: subprocess.Popen, conn: multiprocessing.connection.Connection) -> None:
        self.process = process
        self.conn = conn
        self.job: _LocalJob | None = None
        self.retiring = False  # it answered "interrupted" and is exiting: no new cell


class LocalExecutor(Executor):
    """Runs cells in at most `settings.workers` (default os.cpu_count()) worker processes."""

    name = "local"

    def __init__(
        self,
        settings: ExecutorSettings | None = None,
        train_fn: runner.TrainFn | None = None,
        sink_factory: runner.SinkFactory | None = None,
        tensorboard: bool = False,
        wandb: bool = False,
    ) -> None:
        settings = settings or ExecutorSettings()
        workers = settings.workers if settings.workers is not None else (os.cpu_count() or 1)
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
            raise ExecutorError(f"workers={workers!r}: must be a positive integer")
        self.workers = workers
        self._train_ref = function_ref(train_fn)
        self._sink_ref = function_ref(sink_factory)
        self.tensorboard = tensorboard
        self.wandb = wandb
        self._queue: deque[_LocalJob] = deque()
        self._pool: list[_Worker] = []
        self._lock = threading.Lock()
        self._wake_r, self._wake_w = os.pipe()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self.worker_starts = 0
        self.crash: str | None = None

    # ---- public interface

    def map_cells(self, cell_dirs: Sequence[Path]) -> list[CellJob]:
        if self._stopping.is_set():
            raise ExecutorError("executor is shut down")
        jobs = [_LocalJob(Path(d)) for d in cell_dirs]
        with self._lock:
            self._queue.extend(jobs)
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._dispatch, name="madpo-local-executor", daemon=True
                )
                self._thread.start()
        self._wake()
        return list(jobs)

    def shutdown(self) -> None:
        if self._stopping.is_set() and self._thread is None:
            return
        self._stopping.set()
        self._wake()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)

    def wait(
        self,
        jobs: Sequence[CellJob],
        on_tick: Callable[[], None] | None = None,
        tick_seconds: float = 1.0,
    ) -> dict[str, str]:
        # Like Executor.wait, but returns as soon as the last job ends instead of at the next tick.
        while True:
            if self.crash is not None:
                raise ExecutorError(self.crash)
            pending = [job for job in jobs if not job.done()]
            if on_tick is not None:
                on_tick()
            if not pending:
                return {job.cell_id: job.result() for job in jobs}
            first = pending[0]
            if isinstance(first, _LocalJob):
                first._finished.wait(tick_seconds)
            else:
                time.sleep(tick_seconds)

    # ---- dispatcher thread

    def _wake(self) -> None:
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")

    def _start_worker(self) -> _Worker:
        # A fresh interpreter (not fork, not multiprocessing's spawn, which re-imports the launcher's main
        # module): thread caps are in its environment before anything there imports torch.
        parent_sock, child_sock = socket.socketpair()
        env = dict(os.environ, **SINGLE_THREAD_ENV)
        env[PARENT_ENV] = str(os.getpid())
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "harness.executors.local",
                str(child_sock.fileno()),
                self._train_ref,
                self._sink_ref,
                TENSORBOARD_ARG if self.tensorboard else "",
                WANDB_ARG if self.wandb else "",
            ],
            pass_fds=(child_sock.fileno(),),
            env=env,
            stdin=subprocess.DEVNULL,
        )
        child_sock.close()
        self.worker_starts += 1
        return _Worker(process, multiprocessing.connection.Connection(parent_sock.detach()))

    def _next_job(self) -> _LocalJob | None:
        with self._lock:
            while self._queue:
                job = self._queue.popleft()
                if job.cancel_requested:
                    job._finish(CANCELLED, "cancelled")
                    continue
                return job
        return None

    def _assign(self) -> None:
        if self.crash is not None:
            return  # the sweep is stopping (a full disk): start nothing more
        for worker in self._pool:
            if worker.job is None and not worker.retiring and worker.process.poll() is None:
                job = self._next_job()
                if job is None:
                    return
                self._send(worker, job)
        while len(self._pool) < self.workers:
            job = self._next_job()
            if job is None:
                return
            worker = self._start_worker()
            self._pool.append(worker)
            self._send(worker, job)

    def _send(self, worker: _Worker, job: _LocalJob) -> None:
        worker.job = job
        job._state = RUNNING
        try:
            worker.conn.send(str(job.cell_dir))
        except OSError:
            worker.retiring = True  # it is gone; _collect reaps it and puts the cell back

    def _put_back(self, job: _LocalJob) -> None:
        job._state = PENDING
        job.handoffs += 1
        with self._lock:
            self._queue.appendleft(job)

    def _cell_status(self, job: _LocalJob) -> str | None:
        try:
            return runner.runstate.read_state(job.cell_dir)["status"]
        except runner.runstate.RunStateError:
            return None

    def _stop_sweep(self, line: str) -> None:
        """End the sweep with one line: wait() raises it, shutdown() leaves the other cells resumable."""
        if self.crash is None:
            self.crash = (
                f"{line}; the sweep stopped (every unfinished cell is resumable: free space and run it again)"
            )

    def _mark_lost(self, job: _LocalJob, reason: str) -> bool:
        """runner.mark_lost, where a state that cannot be written ends the sweep in one line."""
        try:
            return runner.mark_lost(job.cell_dir, reason)
        except runner.runstate.RunStateError:
            return False  # a damaged record or a linked directory: the cell's own line says it
        except OSError as exc:
            self._stop_sweep(runner.runstate.disk_error_line(exc, job.cell_dir))
            return False

    def _settle(self, job: _LocalJob, result: str, error: str | None) -> None:
        """Finish a job with its worker's answer."""
        if result == DISK_FULL:
            self._stop_sweep(error or f"{job.cell_dir}: the file system is full")
            job._finish(INTERRUPTED, "interrupted", error)
            return
        if result == "interrupted":
            if self._cell_status(job) == "pending" and not self._stopping.is_set():
                self._put_back(job)  # stopped before the cell started: another worker takes it
            else:
                job._finish(INTERRUPTED, "interrupted")
            return
        if error is not None:
            self._mark_lost(job, error)
        job._finish(FINISHED, result, error)

    def _dispatch(self) -> None:
        try:
            self._dispatch_loop()
        except BaseException as exc:  # a bug here must not leave wait() blocked forever
            self.crash = f"local executor dispatcher failed: {type(exc).__name__}: {exc}"
            raise
        finally:
            self._stop_workers()

    def _dispatch_loop(self) -> None:
        while not self._stopping.is_set():
            self._assign()
            # A worker's socket becomes readable when it answers and when it dies (EOF).
            ready = multiprocessing.connection.wait(
                [self._wake_r] + [w.conn for w in self._pool], timeout=5.0
            )
            if self._wake_r in ready:
                os.read(self._wake_r, 4096)
            for worker in list(self._pool):
                self._collect(worker)

    def _take_answers(self, worker: _Worker) -> bool:
        """Read every answer the worker has sent; return False when its socket reached EOF (it died)."""
        while True:
            try:
                if not worker.conn.poll():
                    return True
                cell_dir, result, error = worker.conn.recv()
            except (EOFError, OSError):
                return False
            job, worker.job = worker.job, None
            if result == "interrupted":
                worker.retiring = True  # it was sent SIGTERM and is exiting
            if job is None or str(job.cell_dir) != cell_dir:
                continue
            self._settle(job, result, error)

    def _reap(self, worker: _Worker) -> int:
        try:
            return worker.process.wait(timeout=STOP_GRACE_SECONDS)
        except subprocess.TimeoutExpired:
            worker.process.kill()
            return worker.process.wait()

    def _collect(self, worker: _Worker) -> None:
        """Take a worker's answers; when it died, record the cell it held as failed and drop it."""
        if self._take_answers(worker) and worker.process.poll() is None:
            return
        code = self._reap(worker)
        self._pool.remove(worker)
        worker.conn.close()
        job, worker.job = worker.job, None
        if job is None:
            return
        if self._stopping.is_set() or self.crash is not None:
            job._finish(INTERRUPTED, "interrupted")
            return
        how = f"signal {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
        reason = f"worker process {worker.process.pid} died ({how}) while running this cell"
        if self._mark_lost(job, reason):
            job._finish(FINISHED, "failed", reason)
            return
        status = self._cell_status(job)
        if status == "pending" and job.handoffs < MAX_HANDOFFS:
            self._put_back(job)  # it never started: a fresh worker takes it
        elif status in ("done", "failed"):
            job._finish(FINISHED, status)  # it ended before the worker could say so
        else:
            job._finish(FINISHED, "failed", reason)

    def _stop_workers(self) -> None:
        """Stop every worker: idle ones get None, busy ones SIGTERM (their cell stays resumable)."""
        for worker in self._pool:
            with contextlib.suppress(OSError, ValueError):
                if worker.job is None:
                    worker.conn.send(None)
                else:
                    worker.process.send_signal(signal.SIGTERM)
        for worker in self._pool:
            self._reap(worker)
            self._take_answers(worker)  # a cell that finished just before the signal counts as finished
            if worker.job is not None:
                worker.job._finish(INTERRUPTED, "interrupted")
                worker.job = None
            worker.conn.close()
        self._pool.clear()
        with self._lock:
            while self._queue:
                self._queue.popleft()._finish(CANCELLED, "cancelled")


if __name__ == "__main__":
    _worker_main(
        int(sys.argv[1]),
        sys.argv[2],
        sys.argv[3],
        sys.argv[4] == TENSORBOARD_ARG,
        len(sys.argv) > 5 and sys.argv[5] == WANDB_ARG,
    )
