"""Checkpoint files that hold only tensors and plain data, with a digest checked before loading.

Layout: one header line `madpo-checkpoint sha256=<hex of the body>` and then the body, a `torch.save`
archive. Loading checks the digest first and then unpickles with `weights_only=True`, so a damaged file
is refused instead of silently resumed from, and a crafted one cannot run code. NumPy arrays (env
physics, RNG states) are stored as tensors under a marker and come back as arrays, because the
weights-only unpickler does not take NumPy objects.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import os
import secrets
from pathlib import Path
from typing import Any

import numpy as np
import torch

MAGIC = b"madpo-checkpoint sha256="
_ARRAY = "__ndarray__"  # marks a dict that stands for a NumPy array


class CheckpointError(ValueError):
    """A checkpoint that must not be used; the message is one line naming the file and what to do."""


def to_plain(value: Any) -> Any:
    """NumPy arrays and scalars inside `value` as tensors and Python numbers (containers rebuilt)."""
    if isinstance(value, np.ndarray):
        return {_ARRAY: torch.from_numpy(np.array(value, copy=True))}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: to_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(to_plain(v) for v in value)
    return value


def from_plain(value: Any) -> Any:
    """Inverse of `to_plain`: the marked tensors back to NumPy arrays."""
    if isinstance(value, dict):
        if set(value) == {_ARRAY}:
            return value[_ARRAY].numpy()
        return {k: from_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(from_plain(v) for v in value)
    return value


def save(path: Path, payload: dict[str, Any]) -> None:
    """Write `payload` atomically: a kill leaves either the previous checkpoint or this one, whole.

    The bytes go to a new temporary file beside `path` (a unique name, created with O_EXCL and
    O_NOFOLLOW, so a link planted there is never written through) that is then renamed over `path`; a
    directory that is a link is refused. When a write fails (a full disk), the temporary file is
    removed, the previous checkpoint is kept, and the OSError names `path`.
    """
    path = Path(path)
    body = io.BytesIO()
    torch.save(to_plain(payload), body)
    data = body.getvalue()
    if path.parent.is_symlink():
        raise OSError(
            errno.ELOOP, "its directory is a symbolic link; refusing to write through it", str(path)
        )
    tmp = _create_temp(path)
    try:
        with open(tmp, "r+b") as f:
            f.write(MAGIC + hashlib.sha256(data).hexdigest().encode() + b"\n")
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and exc.filename is None:
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        raise
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)  # the rename itself survives a crash
    finally:
        os.close(fd)


def _create_temp(path: Path) -> Path:
    """A new empty file `.<name>.<pid>.<random>.tmp` beside `path`, created with O_EXCL and O_NOFOLLOW."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        try:
            os.close(os.open(tmp, flags, 0o666))
        except FileExistsError:
            continue
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        return tmp
    raise FileExistsError(errno.EEXIST, "no unique temporary name", str(path))


def load(path: Path) -> dict[str, Any]:
    """Read a checkpoint written by `save`; raise CheckpointError unless it is whole and plain data."""
    remedy = "move it away to start the run over"
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read the checkpoint ({exc.strerror}); {remedy}") from None
    header, _, body = data.partition(b"\n")
    if not header.startswith(MAGIC):
        raise CheckpointError(
            f"{path}: not a madpo checkpoint with a digest (from another program or a madpo before "
            f"digests); {remedy}"
        )
    if hashlib.sha256(body).hexdigest().encode() != header[len(MAGIC) :]:
        raise CheckpointError(
            f"{path}: damaged (its SHA-256 does not match the digest written with it); {remedy}"
        )
    try:
        payload = torch.load(io.BytesIO(body), weights_only=True)
    except Exception as exc:  # the weights-only unpickler refuses anything but tensors and plain data
        reason = " ".join(str(exc).split())[:160]
        raise CheckpointError(
            f"{path}: holds more than tensors and plain data ({reason}); {remedy}"
        ) from None
    if not isinstance(payload, dict):
        raise CheckpointError(f"{path}: not a madpo checkpoint (top level is not a mapping); {remedy}")
    return from_plain(payload)
