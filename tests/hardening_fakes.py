"""Train and sink functions for the hardening tests' worker processes (no tests here).

Worker processes import these by name, so they live in a plain module beside the tests."""

from __future__ import annotations

import errno
import threading
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from madpo.sink import MetricSink

# Set by a test in its own process: the in-process cell waits on it (a cell "a sweep is running").
RELEASE = threading.Event()
STARTED = threading.Event()


def full_disk_train(cfg: DictConfig, run_dir: Path, sink: MetricSink, on_progress: Any = None) -> dict:
    """A run whose checkpoint write meets a full disk."""
    sink.begin(0)
    raise OSError(errno.ENOSPC, "No space left on device", str(Path(run_dir) / "checkpoint.pt"))


def failing_sink(path: Path, flush_seconds: float) -> MetricSink:
    """A sink that cannot be made: a failure around the run, answered with an error by the worker."""
    raise RuntimeError("this sink cannot be made")


def waiting_train(cfg: DictConfig, run_dir: Path, sink: MetricSink, on_progress: Any = None) -> dict:
    """A run that holds its cell until the test releases it."""
    sink.begin(0)
    STARTED.set()
    RELEASE.wait(60)
    return {}
