"""A live CSV view of a run: metrics.csv (one row per iteration record) and eval.csv (one row per
evaluation) beside run.mcap, written as a MetricSink and flushed as training goes.

run.mcap stays the record of truth; the CSV files are for a spreadsheet, pandas or `tail -f`. The
columns are the records' field names in the order the first record had them; a later record with a
field the header lacks rewrites the file with the wider header (earlier rows leave it empty). A value
that is None is an empty cell; a list or mapping is written as JSON. A resumed run (begin with
start_iteration > 0) keeps the rows of earlier iterations and drops what an interrupted attempt wrote
from its start iteration on, as run.mcap does.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any, TextIO

from madpo.sink import TOPIC_EVAL, TOPIC_ITERATION, MetricSink

METRICS_FILE = "metrics.csv"
EVAL_FILE = "eval.csv"
FILES = {TOPIC_ITERATION: METRICS_FILE, TOPIC_EVAL: EVAL_FILE}


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, list | tuple | dict):
        return json.dumps(value, sort_keys=True)
    return str(value)


class _Table:
    """One CSV file: its header, and an open handle appending rows."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.columns: list[str] = []
        self.handle: TextIO | None = None

    def keep_before(self, start_iteration: int) -> None:
        """Drop rows of iterations >= start_iteration (all of them when it is 0); remember the header."""
        if not self.path.exists():
            return
        if start_iteration <= 0:
            self.path.unlink()
            return
        with self.path.open(newline="") as handle:
            reader = csv.DictReader(handle)
            columns = list(reader.fieldnames or [])
            rows = [row for row in reader if _iteration(row) < start_iteration]
        self._rewrite(columns, rows)

    def _rewrite(self, columns: list[str], rows: list[dict[str, str]]) -> None:
        self.close()
        tmp = self.path.with_name(self.path.name + ".tmp")
        with tmp.open("w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=columns, restval="")
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, self.path)
        self.columns = columns

    def append(self, record: dict[str, Any]) -> None:
        new = [key for key in record if key not in self.columns]
        if new:
            rows: list[dict[str, str]] = []
            if self.path.exists() and self.columns:
                self.close()
                with self.path.open(newline="") as handle:
                    rows = list(csv.DictReader(handle))
            self._rewrite(self.columns + new, rows)
        if self.handle is None:
            self.handle = self.path.open("a", newline="")
        csv.writer(self.handle).writerow([_cell(record.get(key)) for key in self.columns])

    def flush(self) -> None:
        if self.handle is not None:
            self.handle.flush()

    def close(self) -> None:
        if self.handle is not None:
            self.handle.close()
            self.handle = None


def _iteration(row: dict[str, str]) -> int:
    try:
        return int(float(row.get("iteration") or 0))
    except ValueError:
        return 0


class CsvSink:
    """A MetricSink writing <run_dir>/metrics.csv (iteration records) and <run_dir>/eval.csv (evaluations);
    the other topics (episodes) are in run.mcap only. Rows are flushed as they are written."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = Path(run_dir)
        self.tables = {topic: _Table(self.run_dir / name) for topic, name in FILES.items()}

    def begin(self, start_iteration: int) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        for table in self.tables.values():
            table.keep_before(start_iteration)

    def write(self, topic: str, record: dict[str, Any]) -> None:
        table = self.tables.get(topic)
        if table is not None:
            table.append(record)
            table.flush()

    def set_metadata(self, name: str, data: dict[str, str]) -> None:
        pass  # config and versions live in run.mcap and config.yaml

    def flush(self) -> None:
        for table in self.tables.values():
            table.flush()

    def close(self) -> None:
        for table in self.tables.values():
            table.close()


def with_csv(sink: MetricSink, run_dir: Path) -> MetricSink:
    """`sink`, teed into <run_dir>/metrics.csv and eval.csv (after it, so run.mcap has a record first)."""
    from harness.tensorboard import TeeSink

    return TeeSink(sink, CsvSink(run_dir))
