"""Run-log throughput: McapSink writes, read_run reads, side by side with mcap's own seeking reader.

    .venv/bin/python benchmarks/bench_runlog.py

The report reads ~250 logs of ~500 iterations; the target is well under 0.1 s per such log.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from unittest import mock

from mcap.reader import make_reader
from mcap.writer import IndexType

from harness import runlog
from harness.runlog import McapSink, read_run
from madpo.sink import TOPIC_EPISODE, TOPIC_ITERATION

ITERATIONS = 500
EPISODES_PER_ITERATION = 4  # 20 envs x 200 steps with 1000-step episodes
# The shape of a trainer's iteration record: ~25 numbers.
ITERATION_FIELDS = [
    "env_steps", "wall_time", "cpu_time", "steps_per_s", "episode_return", "episode_length",
    "loss/policy", "loss/value", "entropy", "kl_old", "clip_fraction", "grad_norm/actor",
    "grad_norm/critic", "lr/actor", "lr/critic", "value/mean", "advantage/std", "factor/mean",
    "div/inter", "div/intra", "incentive",
]  # fmt: skip


def _iteration_record(i: int) -> dict[str, Any]:
    record: dict[str, Any] = {"iteration": i}
    record.update({name: (i + 1) * 0.123456789 + k for k, name in enumerate(ITERATION_FIELDS)})
    return record


def _write_log(path: Path, iterations: int, flush_each_iteration: bool) -> int:
    """A trainer-shaped log; returns the number of records written."""
    sink = McapSink(path)
    sink.begin(0)
    sink.set_metadata("config", {"yaml": "algo:\n  name: madpo\n" * 50})
    count = 0
    for i in range(iterations):
        for j in range(EPISODES_PER_ITERATION):
            sink.write(
                TOPIC_EPISODE,
                {"iteration": i, "env_steps": 4000 * i + 1000 * j, "return": 1.5 * j, "length": 1000},
            )
        sink.write(TOPIC_ITERATION, _iteration_record(i))
        count += EPISODES_PER_ITERATION + 1
        if flush_each_iteration:
            sink.flush()
    sink.close()
    return count


def _read_with_seeking_reader(path: Path) -> dict[str, list[dict[str, Any]]]:
    """The reference: mcap's SeekingReader plus one json.loads per message (complete files only)."""
    records: dict[str, list[dict[str, Any]]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _, channel, message in reader.iter_messages(log_time_order=False):
            records.setdefault(channel.topic, []).append(json.loads(message.data))
        {m.name: m.metadata for m in reader.iter_metadata()}
    return records


def _median_seconds(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp_dir = Path(tmp)
        print(
            f"McapSink / read_run benchmark ({ITERATIONS} iterations x {EPISODES_PER_ITERATION + 1} records)"
        )

        # Writing: chunks closed by the timer only, and the trainer's flush() (chunk + fsync) per iteration.
        big = tmp_dir / "big.mcap"
        start = time.perf_counter()
        n_big = _write_log(big, 10 * ITERATIONS, flush_each_iteration=False)
        write_s = time.perf_counter() - start
        print(f"write, chunks on the 2 s timer:   {n_big / write_s:10.0f} records/s  ({n_big} records)")
        log_path = tmp_dir / "run.mcap"
        start = time.perf_counter()
        n_log = _write_log(log_path, ITERATIONS, flush_each_iteration=True)
        flush_s = time.perf_counter() - start
        print(
            f"write, flush()+fsync per iteration: {n_log / flush_s:8.0f} records/s  "
            f"({flush_s / ITERATIONS * 1e3:.2f} ms per iteration incl. fsync)"
        )

        # Reading throughput on the big file.
        read_big = _median_seconds(lambda: read_run(big), 5)
        print(f"read_run throughput:              {n_big / read_big:10.0f} records/s")

        # The report's case: one 500-iteration log, one chunk per iteration, complete and cut short.
        assert read_run(log_path).records == _read_with_seeking_reader(log_path)
        ours = _median_seconds(lambda: read_run(log_path), 15)
        theirs = _median_seconds(lambda: _read_with_seeking_reader(log_path), 15)
        cut = tmp_dir / "cut.mcap"
        data = log_path.read_bytes()
        cut.write_bytes(data[: len(data) * 2 // 3])
        damaged = _median_seconds(lambda: read_run(cut), 15)
        size_kib = len(data) / 1024
        print(f"500-iteration log ({size_kib:.0f} KiB, {ITERATIONS} chunks, {n_log} records):")
        print(f"  read_run, complete file:          {ours * 1e3:7.1f} ms")
        print(f"  read_run, truncated (no footer):  {damaged * 1e3:7.1f} ms")
        print(
            f"  mcap SeekingReader + json.loads:  {theirs * 1e3:7.1f} ms   "
            f"(read_run takes {ours / theirs:.2f}x its time)"
        )
        print(f"  250 such logs with read_run:      {250 * ours:7.1f} s  (target: well under 0.1 s per log)")

        # Message indexes (written since viewers need them) against the layout without them, same records.
        before = tmp_dir / "no_message_indexes.mcap"
        with mock.patch.object(
            runlog, "_INDEX_TYPES", IndexType.CHUNK | IndexType.METADATA | IndexType.ATTACHMENT
        ):
            _write_log(before, ITERATIONS, flush_each_iteration=True)
        assert read_run(before).records == read_run(log_path).records
        without = _median_seconds(lambda: read_run(before), 15)
        now = _median_seconds(lambda: read_run(log_path), 15)
        print("message indexes, the same 500-iteration log read by read_run:")
        print(f"  without (before): {without * 1e3:7.1f} ms, {before.stat().st_size / 1024:6.0f} KiB")
        print(
            f"  with (now):       {now * 1e3:7.1f} ms, {size_kib:6.0f} KiB   "
            f"({now / without:.2f}x the read time, {len(data) / before.stat().st_size:.2f}x the size)"
        )


if __name__ == "__main__":
    main()
