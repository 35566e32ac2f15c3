"""The metric sink the trainer writes to, and the metric topics, defined once.

The trainer knows nothing about files: it hands records to a `MetricSink`. The harness supplies
an MCAP-backed sink (harness/runlog.py); tests may supply an in-memory one.
"""

from __future__ import annotations

from typing import Any, Protocol

# Topics (MCAP channels). Every record carries an integer "iteration" field.
TOPIC_ITERATION = "iteration"  # one record per training iteration: losses, returns, timing
TOPIC_EPISODE = "episode"  # one record per completed episode: return, length, env_steps
TOPIC_EVAL = "eval"  # one record per deterministic evaluation (madpo/evaluate.py)


class MetricSink(Protocol):
    """Where a training run sends its metrics."""

    def begin(self, start_iteration: int) -> None:
        """Called once before the first record. Records with iteration >= start_iteration that an
        earlier, interrupted attempt wrote must be dropped, so a resumed run has no duplicates."""

    def write(self, topic: str, record: dict[str, Any]) -> None:
        """Append one JSON-serialisable record to a topic."""

    def set_metadata(self, name: str, data: dict[str, str]) -> None:
        """Attach string metadata (resolved config, versions) to the log."""

    def flush(self) -> None:
        """Make everything written so far durable (called after each iteration and checkpoint)."""

    def close(self) -> None:
        """Finish the log (footer, summary). A run that reaches here is complete."""


class MemorySink:
    """A MetricSink that keeps records in lists; for tests and in-process use."""

    def __init__(self) -> None:
        self.records: dict[str, list[dict[str, Any]]] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.closed = False

    def begin(self, start_iteration: int) -> None:
        for topic, recs in self.records.items():
            self.records[topic] = [r for r in recs if r["iteration"] < start_iteration]

    def write(self, topic: str, record: dict[str, Any]) -> None:
        self.records.setdefault(topic, []).append(dict(record))

    def set_metadata(self, name: str, data: dict[str, str]) -> None:
        self.metadata[name] = dict(data)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True
