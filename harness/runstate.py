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
interrupted and resumes from its checkpoint. Every writer of a cell's files (a sweep's worker,
`madpo train --run-dir`, a sweep preparing or marking its cells) holds it; the lock file names the
holder's pid and host.

Links: a cell directory that is a symbolic link is refused, the lock is opened with O_NOFOLLOW, and
every file is written to a temporary file with a unique name created with O_EXCL and then renamed
into place, so no write goes through a link planted in a cell directory.

A full disk: DISK_ERRORS (ENOSPC, EDQUOT, EROFS) end a write with an OSError naming the file, and the
temporary file is removed; `disk_error_line` is its one line.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import functools
import json
import os
import secrets
import socket
import stat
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
PLUGINS_FILE = "plugins.json"  # the MADPO_PLUGINS a run was trained with (madpo/plugins.py)

ID_HASH_CHARS = 12


# Errors of a full or read-only file system: a run (or a sweep) that meets one stops with one line.
DISK_ERRORS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS})

# How long CellLock.acquire keeps trying while another open file description holds the lock: a probe
# (is_locked) holds it for microseconds, a running cell for as long as it runs.
ACQUIRE_RETRY_SECONDS = 0.2


class RunStateError(RuntimeError):
    """A damaged or missing state record; the message is one line naming the file."""


class CellLockedError(RunStateError):
    """Another live process holds a run directory's lock; the message names its pid and host."""


class DiskFullError(RunStateError):
    """A run or a sweep stopped on a full (or read-only) file system; the message is one line."""


def is_disk_error(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and exc.errno in DISK_ERRORS


def disk_error_line(exc: OSError, where: Path | str | None = None) -> str:
    """`<path>: <reason>` for a write refused by the file system, on one line."""
    path = exc.filename or where or "?"
    return f"{path}: {exc.strerror or exc}"


def with_filename(exc: OSError, path: Path | str) -> OSError:
    """`exc` with `path` as its filename when it has none (a write on an open file names nothing)."""
    if exc.filename is not None or exc.errno is None:
        return exc
    return OSError(exc.errno, exc.strerror or str(exc), str(path))


def refuse_linked_dir(directory: Path) -> None:
    """Raise RunStateError when `directory` is a symbolic link (its run would be written elsewhere)."""
    try:
        mode = os.lstat(directory).st_mode
    except FileNotFoundError:
        return
    if stat.S_ISLNK(mode):
        raise RunStateError(
            f"{directory}: is a symbolic link; a run directory must be a real directory (refusing to "
            "write through it)"
        )


def create_temp(path: Path) -> tuple[int, Path]:
    """A new file `.<name>.<pid>.<random>.tmp` beside `path`, created with O_EXCL and O_NOFOLLOW."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        try:
            return os.open(tmp, flags, 0o666), tmp  # the umask applies, as for open(path, "w")
        except FileExistsError:
            continue
        except OSError as exc:
            raise with_filename(exc, path) from None
    raise FileExistsError(errno.EEXIST, "no unique temporary name", str(path))


@contextlib.contextmanager
def temp_file_for(path: Path, mode: str = "wb") -> Iterator[tuple[Any, Path]]:
    """Open a new temporary file beside `path` (unique name, O_EXCL, never through a link).

    Yields (file, temp path). The caller writes and renames it into place inside the block; when the
    block raises, the temporary file is removed and an OSError is re-raised naming `path`.
    """
    path = Path(path)
    fd, tmp = create_temp(path)
    try:
        with os.fdopen(fd, mode) as f:
            yield f, tmp
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError):
            raise with_filename(exc, path) from None
        raise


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
    return f"{algo}_{env}_s{seed}_{config_digest(config_yaml)}"


def config_digest(config_yaml: str, version: str | None = None) -> str:
    """The hash part of a cell id: of the config's YAML and the code version (today's by default)."""
    import hashlib  # loads OpenSSL: here, not in every `madpo status` and `ls`

    version = code_version() if version is None else version
    return hashlib.sha256(f"madpo {version}\n{config_yaml}".encode()).hexdigest()[:ID_HASH_CHARS]


def now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def write_json_atomic(path: Path, data: dict[str, Any], durable: bool = True) -> None:
    """Write JSON to a temporary file in the same directory, then os.replace it into place.

    Readers see the old or the new file, never half of one. `durable` fsyncs first, so the new content
    also survives a power loss; progress files, rewritten every iteration and only advisory, skip it.
    """
    text = json.dumps(data, indent=1, sort_keys=True) + "\n"
    _write_atomic(Path(path), text, durable)


def write_text_atomic(path: Path, text: str) -> None:
    _write_atomic(Path(path), text, durable=True)


def _write_atomic(path: Path, text: str, durable: bool) -> None:
    with temp_file_for(path, "w") as (f, tmp):
        f.write(text)
        f.flush()
        if durable:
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
    for key, kind in _STATE_FIELDS.items():
        value = state.get(key)
        if value is not None and not _is_kind(value, kind):
            shown = repr(value)
            shown = shown if len(shown) <= 40 else shown[:37] + "..."
            raise RunStateError(f"{path}: {key} must be {_KIND_NAMES[kind]}, got {shown}")
    return state


# Fields of a state record that the harness computes with, and what each must hold when present.
_STATE_FIELDS = {
    "attempts": "count",
    "seed": "int",
    "total_steps": "count",
    "cell_id": "str",
    "error_tail": "str",
}
_KIND_NAMES = {"count": "an integer >= 0", "int": "an integer", "str": "a string"}


def _is_kind(value: Any, kind: str) -> bool:
    if kind == "str":
        return isinstance(value, str)
    if isinstance(value, bool) or not isinstance(value, int):
        return False
    return kind == "int" or value >= 0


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


def record_plugins(run_dir: Path) -> None:
    """Write the run's plugins.json when MADPO_PLUGINS is set: its entries, file paths made absolute, so
    that `madpo eval` can load the same plugins later from any directory. Beside them, `cwd` records
    where the run was started, for a reader tracing a module name to its source (nothing reads it back).
    Unset: nothing is written (a run's scenario and algorithm then come from the package)."""
    from madpo import plugins  # the standard library only

    entries = [str(Path(e).resolve()) if plugins.is_path(e) else e for e in plugins.entries()]
    if entries:
        write_json_atomic(Path(run_dir) / PLUGINS_FILE, {plugins.ENV_VAR: entries, "cwd": os.getcwd()})


def recorded_plugins(run_dir: Path) -> list[str]:
    """The MADPO_PLUGINS entries a run recorded (record_plugins); [] when it recorded none. A damaged
    plugins.json raises RunStateError, in one line naming it."""
    from madpo import plugins

    path = Path(run_dir) / PLUGINS_FILE
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return []
    except (OSError, ValueError) as exc:
        raise RunStateError(
            f"{path}: unreadable ({exc}); delete it and set {plugins.ENV_VAR} by hand"
        ) from None
    entries = data.get(plugins.ENV_VAR) if isinstance(data, dict) else None
    if not isinstance(entries, list) or not all(isinstance(e, str) and e for e in entries):
        raise RunStateError(
            f"{path}: {plugins.ENV_VAR} is not a list of entries; delete it and set it by hand"
        )
    return entries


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
    inside one process (the in-process executor and the tests rely on that). The lock file is opened with
    O_NOFOLLOW and the cell directory must not be a link (RunStateError otherwise): nothing is written
    through a link.
    """

    def __init__(self, cell_dir: Path) -> None:
        self.cell_dir = Path(cell_dir)
        self.path = self.cell_dir / LOCK_FILE
        self._fd: int | None = None

    def acquire(self, record_pid: bool = True) -> bool:
        """Take the lock if no one holds it; return whether this object now holds it.

        A conflict is tried again for ACQUIRE_RETRY_SECONDS, so a probe of `is_locked` that holds the
        lock for an instant never makes an acquire fail.
        """
        if self._fd is not None:
            return True
        refuse_linked_dir(self.cell_dir)
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise RunStateError(
                    f"{self.path}: is a symbolic link; refusing to write through it (remove it)"
                ) from None
            raise
        try:
            got = _flock_with_retries(fd)
            if got and record_pid:
                # The holder's pid and host, for people and error messages; the lock itself is the flock.
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
        except OSError:
            os.close(fd)
            raise
        if not got:
            os.close(fd)
            return False
        self._fd = fd
        return True

    def holder(self) -> str:
        """Who holds the lock, as its file says: "pid 123 on host h" (or what is known of it)."""
        return lock_holder(self.cell_dir)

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


def lock_holder(cell_dir: Path) -> str:
    """The holder recorded in a cell's lock file: "pid 123 on host h", or "an unknown process"."""
    try:
        fd = os.open(Path(cell_dir) / LOCK_FILE, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return "an unknown process"
    try:
        words = os.read(fd, 512).decode(errors="replace").split()
    except OSError:
        words = []
    finally:
        os.close(fd)
    if not words or not words[0].isdigit():
        return "an unknown process"
    host = f" on host {words[1][:64]}" if len(words) > 1 else ""
    return f"pid {words[0]}{host}"


def _flock_with_retries(fd: int) -> bool:
    deadline = time.monotonic() + ACQUIRE_RETRY_SECONDS
    pause = 0.001
    while True:
        if _try_flock(fd):
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(pause)
        pause = min(pause * 2, 0.05)


def _try_flock(fd: int, shared: bool = False) -> bool:
    """Take a non-blocking flock on `fd`; False when another open file description holds a conflicting one."""
    try:
        fcntl.flock(fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return False
        raise
    return True


def is_locked(cell_dir: Path) -> bool:
    """Whether some live process (this one included) holds the cell's lock.

    Probes with a shared lock through a read-only descriptor and never creates the lock file, so status
    and ls work on results they may only read, and probes do not conflict with each other (an acquire
    retries past one).
    """
    try:
        fd = os.open(cell_dir / LOCK_FILE, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return False  # no lock file, or a link in its place: no process runs the cell through it
    try:
        if not _try_flock(fd, shared=True):  # flock does not need write access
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
