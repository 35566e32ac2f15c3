"""Cells on disk: identity, state records, progress files and per-cell locks.

A cell is one training run of a sweep. Its directory, results/<sweep>/<cell_id>/, holds:
  config.yaml    the fully resolved config (what the run trains, read back on resume)
  state.json     status pending|running|done|failed, attempts, error tail, timestamps
  progress.json  the latest iteration's steps and steps/s, for the live view and `madpo status`
  lock           a file the running process holds an exclusive fcntl.flock on
  run.mcap, checkpoint.pt  written by the run log and the trainer

Identity: the cell id is a hash of the resolved config (YAML, keys sorted) and `madpo.__version__`.
The git commit is recorded in state.json but is not part of the id, so a new commit or a dirty tree
does not silently orphan finished cells; bump `madpo.__version__` when a change must invalidate
finished results.

Locks: the lock is an flock held by the process that runs the cell, so the OS releases it when
that process dies, however it dies. A state of "running" with no lock held means the run was
interrupted and resumes from its checkpoint.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import functools
import json
import os
import subprocess
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import madpo

# madpo owns the names of the files it writes into or reads from a run directory; re-exported here
# so the harness finds every name of a cell directory in one module.
from madpo.run_files import CHECKPOINT_FILE as CHECKPOINT_FILE
from madpo.run_files import CONFIG_FILE as CONFIG_FILE

STATUSES = ("pending", "running", "done", "failed")
# What `effective_status` can report besides STATUSES: a "running" cell whose process is gone.
INTERRUPTED = "interrupted"

STATE_FILE = "state.json"
PROGRESS_FILE = "progress.json"
LOCK_FILE = "lock"
LOG_FILE = "run.mcap"

ID_HASH_CHARS = 12


class RunStateError(RuntimeError):
    """A damaged or missing state record; the message is one line naming the file."""


def code_version() -> str:
    """The code version that is part of every cell id (see the module docstring for why no git commit)."""
    return madpo.__version__


@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The checkout's commit, with "-dirty" when the tree has uncommitted changes; None outside git.

    Looked up once per process (a worker runs many cells; two git calls per cell add up on short ones).
    """
    root = Path(madpo.__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10
        )
        if commit.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return commit.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def cell_id(algo: str, env: str, seed: int, config_yaml: str) -> str:
    """`<algo>_<env>_s<seed>_<hash>`: readable, and the hash pins the whole resolved config."""
    import hashlib  # loads OpenSSL: here, not in every `madpo status` and `ls`

    digest = hashlib.sha256(f"madpo {code_version()}\n{config_yaml}".encode()).hexdigest()
    return f"{algo}_{env}_s{seed}_{digest[:ID_HASH_CHARS]}"


def now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def write_json_atomic(path: Path, data: dict[str, Any], durable: bool = True) -> None:
    """Write JSON to a temporary file in the same directory, then os.replace it into place.

    Readers see the old or the new file, never half of one. `durable` fsyncs first, so the new content
    also survives a power loss; progress files, rewritten every iteration and only advisory, skip it.
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        json.dump(data, f, indent=1, sort_keys=True)
        f.write("\n")
        if durable:
            f.flush()
            os.fsync(f.fileno())
    os.replace(tmp, path)


def write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_state(cell_dir: Path) -> dict[str, Any]:
    path = cell_dir / STATE_FILE
    try:
        state = json.loads(path.read_text())
    except FileNotFoundError:
        raise RunStateError(f"{path}: no state record (not a cell directory?)") from None
    except (OSError, ValueError) as exc:
        raise RunStateError(f"{path}: unreadable state record ({' '.join(str(exc).split())})") from None
    if not isinstance(state, dict) or state.get("status") not in STATUSES:
        raise RunStateError(f"{path}: status must be one of {', '.join(STATUSES)}")
    return state


def write_state(cell_dir: Path, state: dict[str, Any]) -> None:
    state = dict(state)
    state["updated"] = now()
    write_json_atomic(cell_dir / STATE_FILE, state)


def update_state(cell_dir: Path, **changes: Any) -> dict[str, Any]:
    state = read_state(cell_dir)
    state.update(changes)
    write_state(cell_dir, state)
    return state


def new_state(
    cell_id_: str, sweep: str, algo: str, env: str, seed: int, overrides: dict[str, Any], total_steps: int
) -> dict[str, Any]:
    return {
        "cell_id": cell_id_,
        "sweep": sweep,
        "algo": algo,
        "env": env,
        "seed": seed,
        "overrides": overrides,
        "total_steps": total_steps,
        "status": "pending",
        "attempts": 0,
        "error_tail": None,
        "madpo_version": code_version(),
        "git_commit": None,
        "created": now(),
        "started": None,
        "finished": None,
    }


def read_progress(cell_dir: Path) -> dict[str, Any] | None:
    """The latest progress record, or None when there is none yet or it is being replaced."""
    try:
        data = json.loads((cell_dir / PROGRESS_FILE).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


class CellLock:
    """An exclusive, non-blocking fcntl.flock on <cell_dir>/lock, released when the holder exits or dies.

    flock locks belong to an open file description, so a second CellLock on the same cell conflicts even
    inside one process (the in-process executor and the tests rely on that).
    """

    def __init__(self, cell_dir: Path) -> None:
        self.path = cell_dir / LOCK_FILE
        self._fd: int | None = None

    def acquire(self, record_pid: bool = True) -> bool:
        """Take the lock if no one holds it; return whether this object now holds it."""
        if self._fd is not None:
            return True
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            got = _try_flock(fd)
        except OSError:
            os.close(fd)
            raise
        if not got:
            os.close(fd)
            return False
        if record_pid:
            # The holder's pid, for people reading the directory; the lock itself is the flock.
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return True

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> CellLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _try_flock(fd: int) -> bool:
    """Take an exclusive non-blocking flock on `fd`; False when another open file description holds one."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return False
        raise
    return True


def is_locked(cell_dir: Path) -> bool:
    """Whether some live process (this one included) holds the cell's lock.

    Probes through a read-only descriptor and never creates the lock file, so status and ls work on
    results they may only read.
    """
    try:
        fd = os.open(cell_dir / LOCK_FILE, os.O_RDONLY)
    except FileNotFoundError:
        return False
    try:
        if not _try_flock(fd):  # flock does not need write access
            return True
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


@contextlib.contextmanager
def holding_lock(cell_dir: Path) -> Iterator[bool]:
    """Try to hold the cell's lock for a block; yields whether it is held."""
    lock = CellLock(cell_dir)
    got = lock.acquire()
    try:
        yield got
    finally:
        lock.release()


def effective_status(state: dict[str, Any], locked: bool) -> str:
    """The state's status, except a "running" cell that no process holds is INTERRUPTED."""
    if state["status"] == "running" and not locked:
        return INTERRUPTED
    return state["status"]


def cell_dirs(sweep_dir: Path, with_log_only: bool = False) -> list[Path]:
    """Every cell directory under a sweep directory (those with a state record), sorted by name.

    `with_log_only` also counts directories that hold a run log but no state record (a run whose state
    was lost, or a log copied in by hand): the report reads what such a log says about its run."""
    if not sweep_dir.is_dir():
        return []
    found = {p.parent for p in sweep_dir.glob(f"*/{STATE_FILE}")}
    if with_log_only:
        found.update(p.parent for p in sweep_dir.glob(f"*/{LOG_FILE}"))
    return sorted(found)


# A sweep directory: the sweep file as run, and the cell ids of its last expansion.
SWEEP_FILE = "sweep.yaml"
GRID_FILE = "grid.json"


def read_grid(root: Path) -> list[str] | None:
    """The cell ids of the sweep's last expansion (results/<sweep>/grid.json); None if absent or damaged."""
    try:
        data = json.loads((root / GRID_FILE).read_text())
        cells = data["cells"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return [str(c) for c in cells] if isinstance(cells, list) else None


def slurm_tasks(cell_dirs: Iterable[Path]) -> dict[str, Path]:
    """{Slurm job id: cell dir} for the unfinished cells that recorded a Slurm task."""
    tracked: dict[str, Path] = {}
    for cell_dir in cell_dirs:
        try:
            state = read_state(cell_dir)
        except RunStateError:
            continue  # a damaged record is reported by whoever reads the cell for itself
        if state.get("slurm_job_id") and state["status"] in ("pending", "running"):
            tracked[str(state["slurm_job_id"])] = Path(cell_dir)
    return tracked
