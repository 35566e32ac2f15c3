"""Run metrics in TensorBoard: live, beside run.mcap, or converted afterwards from finished MCAP logs.

run.mcap stays the record of truth (crash-safe, resumable, what the report reads); the TensorBoard event
files in <run dir>/tensorboard/ are a view of it for the tool researchers already have open. Every numeric
field of a record becomes the scalar "<topic>/<field>" at the record's env steps.

Live logging is asked for by `madpo train --tensorboard` and `madpo sweep --tensorboard`, an argument passed
down to where each run's sink is made (`with_tensorboard`: the train command; harness.runner.run_cell, through
the executors, for a sweep's cells); `madpo export tensorboard PATH` converts logs already written.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from typing import Any

from madpo.sink import MetricSink

EVENTS_DIR = "tensorboard"
STEP_FIELD = "env_steps"
_NOT_SCALARS = {"iteration", STEP_FIELD}


def scalars(topic: str, record: dict[str, Any]) -> dict[str, float]:
    """The record's finite numbers as TensorBoard tags "<topic>/<field>" (booleans and non-numbers left out);
    a field already named under its topic ("eval/return" of an eval record) keeps its name."""
    out = {}
    for key, value in record.items():
        if key in _NOT_SCALARS or isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if math.isfinite(value):
            out[key if key.startswith(f"{topic}/") else f"{topic}/{key}"] = float(value)
    return out


def _step(record: dict[str, Any]) -> int:
    step = record.get(STEP_FIELD, record.get("iteration", 0))
    return int(step) if isinstance(step, int | float) and not isinstance(step, bool) else 0


class TensorBoardSink:
    """A MetricSink writing TensorBoard events into `log_dir`.

    A resumed run (begin with start_iteration > 0) opens its writer with `purge_step` at the first env step
    of its start iteration (start_iteration x steps_per_iteration + 1), so TensorBoard hides what the
    interrupted attempt wrote from there on; without steps_per_iteration, at its first record's step."""

    def __init__(self, log_dir: Path, steps_per_iteration: int | None = None) -> None:
        self.log_dir = Path(log_dir)
        self.steps_per_iteration = steps_per_iteration
        self._writer: Any = None
        self._start_iteration = 0

    def begin(self, start_iteration: int) -> None:
        self._start_iteration = start_iteration

    def write(self, topic: str, record: dict[str, Any]) -> None:
        step = _step(record)
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            purge = None
            if self._start_iteration > 0:
                spi = self.steps_per_iteration
                purge = self._start_iteration * spi + 1 if spi else step
            self._writer = SummaryWriter(str(self.log_dir), purge_step=purge)
        for tag, value in scalars(topic, record).items():
            self._writer.add_scalar(tag, value, global_step=step)

    def set_metadata(self, name: str, data: dict[str, str]) -> None:
        pass  # config and versions live in run.mcap and config.yaml

    def flush(self) -> None:
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


class TeeSink:
    """Hands every call to each sink in turn: run.mcap first, so it has a record before any view does."""

    def __init__(self, *sinks: MetricSink) -> None:
        self.sinks = sinks

    def begin(self, start_iteration: int) -> None:
        for sink in self.sinks:
            sink.begin(start_iteration)

    def write(self, topic: str, record: dict[str, Any]) -> None:
        for sink in self.sinks:
            sink.write(topic, record)

    def set_metadata(self, name: str, data: dict[str, str]) -> None:
        for sink in self.sinks:
            sink.set_metadata(name, data)

    def flush(self) -> None:
        for sink in self.sinks:
            sink.flush()

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()


def with_tensorboard(
    sink: MetricSink, run_dir: Path, steps_per_iteration: int | None = None, *, live: bool
) -> MetricSink:
    """`sink`, teed into <run_dir>/tensorboard/ when `live` (TensorBoard events as the run goes)."""
    if not live:
        return sink
    return TeeSink(sink, TensorBoardSink(Path(run_dir) / EVENTS_DIR, steps_per_iteration))


def export_log(log_path: Path) -> Path:
    """Convert one run log (complete, or as much as a damaged one holds) into <its dir>/tensorboard/,
    replacing earlier events there; returns that directory."""
    from harness.runlog import read_run

    log = read_run(log_path)
    out = log_path.parent / EVENTS_DIR
    shutil.rmtree(out, ignore_errors=True)
    sink = TensorBoardSink(out)
    for topic, records in log.records.items():
        for record in records:
            sink.write(topic, record)
    sink.close()
    return out
