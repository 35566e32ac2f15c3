"""The MCAP run log: round trips, reading a live file, every truncation, SIGKILL, resume rewrites."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from harness import runlog
from harness.runlog import McapSink, RunLogError, iter_topic, read_run
from madpo.sink import TOPIC_EPISODE, TOPIC_ITERATION


def _iteration_record(i: int) -> dict[str, Any]:
    return {"iteration": i, "env_steps": 4000 * (i + 1), "loss/policy": -0.01 * i, "episode_return": 10.0 + i}


def _episode_record(i: int, j: int) -> dict[str, Any]:
    return {"iteration": i, "env_steps": 4000 * i + 1000 * j, "return": float(i + j), "length": 1000}


def _last_chunk_end(data: bytes) -> int:
    """Where the file's last chunk record ends (message indexes follow each chunk)."""
    at, end = len(runlog.MCAP_MAGIC), None
    while at + 9 <= len(data):
        opcode, length = data[at], int.from_bytes(data[at + 1 : at + 9], "little")
        if opcode == 0x06:  # Chunk
            end = at + 9 + length
        at += 9 + length
    assert end is not None, "no chunk"
    return end


def _write_run(
    path: Path, iterations: range, start: int = 0, close: bool = True, episodes: int = 2
) -> dict[str, list[dict[str, Any]]]:
    """Write one record per iteration and `episodes` episode records, flushing each iteration."""
    sink = McapSink(path, flush_seconds=3600)
    sink.set_metadata("config", {"yaml": "seed: 1\n"})
    sink.begin(start)
    sink.set_metadata("versions", {"torch": "2.13.0", "mcap": "1.6.0"})
    written: dict[str, list[dict[str, Any]]] = {TOPIC_ITERATION: [], TOPIC_EPISODE: []}
    for i in iterations:
        for j in range(episodes):
            written[TOPIC_EPISODE].append(_episode_record(i, j))
            sink.write(TOPIC_EPISODE, written[TOPIC_EPISODE][-1])
        written[TOPIC_ITERATION].append(_iteration_record(i))
        sink.write(TOPIC_ITERATION, written[TOPIC_ITERATION][-1])
        sink.flush()
    if close:
        sink.close()
    return written


def _iterations(records: list[dict[str, Any]]) -> list[int]:
    return [r["iteration"] for r in records]


def test_round_trip_records_metadata_and_seeking_reader(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    written = _write_run(path, range(5))
    log = read_run(path)
    assert log.records == written
    assert log.metadata == {"config": {"yaml": "seed: 1\n"}, "versions": {"torch": "2.13.0", "mcap": "1.6.0"}}
    assert log.complete and log.problem is None

    # The closed file is ordinary MCAP: mcap's seeking reader finds the same messages, JSON-schema
    # channels, strictly increasing log times and a running sequence.
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        messages = list(reader.iter_messages(log_time_order=False))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert metadata == log.metadata
    assert [json.loads(m.data) for _, c, m in messages if c.topic == TOPIC_ITERATION] == written[
        TOPIC_ITERATION
    ]
    times = [m.log_time for _, _, m in messages]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))
    assert [m.sequence for _, _, m in messages] == list(range(len(messages)))
    assert all(m.publish_time == m.log_time for _, _, m in messages)
    schema, channel, _ = next(t for t in messages if t[1].topic == TOPIC_ITERATION)
    assert (channel.message_encoding, schema.encoding) == ("json", "jsonschema")
    spec = json.loads(schema.data)
    assert spec["type"] == "object" and spec["required"] == ["iteration"]
    assert spec["properties"]["iteration"] == {"type": "integer"}
    assert spec["properties"]["loss/policy"] == {"type": ["number", "null"]}


def test_non_finite_and_numpy_values_are_written_as_strict_json(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with McapSink(path) as sink:
        sink.begin(0)
        sink.write(TOPIC_ITERATION, {"iteration": 0, "episode_return": math.nan, "kl": np.float32(0.5)})
        sink.write(TOPIC_ITERATION, {"iteration": 1, "episode_return": math.inf, "shape": np.arange(2)})
    assert read_run(path).records[TOPIC_ITERATION] == [
        {"iteration": 0, "episode_return": None, "kl": 0.5},
        {"iteration": 1, "episode_return": None, "shape": [0, 1]},
    ]


def test_read_while_writer_is_open(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sink = McapSink(path, flush_seconds=3600)
    sink.set_metadata("config", {"yaml": "x: 1\n"})
    sink.begin(0)
    sink.write(TOPIC_ITERATION, _iteration_record(0))
    sink.flush()
    sink.write(TOPIC_ITERATION, _iteration_record(1))  # still in the open chunk
    log = read_run(path)
    assert _iterations(log.records[TOPIC_ITERATION]) == [0]
    assert log.metadata == {"config": {"yaml": "x: 1\n"}}
    assert not log.complete and "run.mcap" in log.problem and "recovered 1 records" in log.problem
    sink.flush()
    assert _iterations(read_run(path).records[TOPIC_ITERATION]) == [0, 1]
    sink.close()
    assert read_run(path).complete


def test_chunk_closes_on_the_timer_without_flush(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sink = McapSink(path, flush_seconds=0.0)  # every write is older than the timer allows
    sink.begin(0)
    for i in range(3):
        sink.write(TOPIC_ITERATION, _iteration_record(i))
        assert _iterations(read_run(path).records[TOPIC_ITERATION]) == list(range(i + 1))
    sink.close()


def test_truncation_at_every_byte_recovers_a_prefix(tmp_path: Path) -> None:
    full = tmp_path / "full.mcap"
    written = _write_run(full, range(4), episodes=1)
    data = full.read_bytes()
    full_metadata = read_run(full).metadata
    cut = tmp_path / "cut.mcap"
    counts = []
    for size in range(len(data) + 1):
        cut.write_bytes(data[:size])
        try:
            log = read_run(cut)
        except RunLogError as exc:
            assert str(cut) in str(exc) and "\n" not in str(exc)
            assert size < 64, f"no recovery at {size} bytes: {exc}"  # only a cut inside the header
            continue
        for topic, records in log.records.items():
            assert records == written[topic][: len(records)], f"not a prefix at {size} bytes"
        assert all(full_metadata[name] == value for name, value in log.metadata.items())
        assert log.complete == (size == len(data))
        assert (log.problem is None) == log.complete
        if log.problem is not None:
            assert log.problem.startswith("cut.mcap: ") and "\n" not in log.problem
        counts.append(sum(len(r) for r in log.records.values()))
    # Recovery grows chunk by chunk as the cut moves on, to everything before the footer.
    assert counts == sorted(counts)
    assert sorted(set(counts)) == [0, 2, 4, 6, 8]


@pytest.mark.parametrize("mask", [0x01, 0x80, 0x5A])
def test_damaged_bytes_never_give_wrong_records(tmp_path: Path, mask: int) -> None:
    # Chunk CRCs, the message sequence and strict record framing catch damage; metadata records have
    # no checksum in MCAP, so only records are checked here. The high bit hits huge length fields.
    full = tmp_path / "full.mcap"
    written = _write_run(full, range(3), episodes=1)
    data = full.read_bytes()
    damaged = tmp_path / "damaged.mcap"
    for offset in range(len(data)):
        flipped = bytearray(data)
        flipped[offset] ^= mask
        damaged.write_bytes(bytes(flipped))
        try:
            log = read_run(damaged)
        except RunLogError as exc:
            assert str(damaged) in str(exc)
            continue
        for topic, records in log.records.items():
            assert records == written.get(topic, [])[: len(records)], f"wrong records, byte {offset} flipped"
        if log.problem is not None:
            assert "\n" not in log.problem


def test_unreadable_files_raise_one_line_errors_naming_the_file(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not an MCAP file at all\n" * 10)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    for path, why in [
        (garbage, "not an MCAP file"),
        (empty, "empty"),
        (tmp_path / "missing.mcap", "no such"),
    ]:
        with pytest.raises(RunLogError, match=why) as info:
            read_run(path)
        assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_header_only_log_reads_as_empty(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    McapSink(path).begin(0)  # a writer killed right after it started
    log = read_run(path)
    assert log.records == {} and not log.complete and "recovered 0 records" in log.problem


def test_sigkilled_writer_loses_at_most_flush_seconds(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    flush_seconds = 0.5
    # The child never calls flush(): only the chunk timer protects its records. After each write it
    # prints the record's time, so the parent knows when the last write returned.
    child = (
        "import sys, time\n"
        "from pathlib import Path\n"
        "from harness.runlog import McapSink\n"
        f"sink = McapSink(Path({str(path)!r}), flush_seconds={flush_seconds})\n"
        "sink.begin(0)\n"
        "i = 0\n"
        "while True:\n"
        "    t = time.time()\n"
        "    sink.write('iteration', {'iteration': i, 't': t})\n"
        "    print(i, t, flush=True)\n"
        "    i += 1\n"
        "    time.sleep(0.005)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE, text=True)
    try:
        first = proc.stdout.readline()
        assert first, "writer did not start"
        time.sleep(2.5)
        os.kill(proc.pid, signal.SIGKILL)
        rest = proc.stdout.read()
    finally:
        proc.kill()
        proc.wait()
    printed = [line.split() for line in [first, *rest.splitlines()] if line.strip()]
    last_write = float(printed[-1][1])
    log = read_run(path)
    recovered = log.records["iteration"]
    assert _iterations(recovered) == list(range(len(recovered)))  # a prefix, no gaps
    must_survive = sum(1 for _, t in printed if float(t) <= last_write - flush_seconds - 0.05)
    assert must_survive > 50
    assert len(recovered) >= must_survive
    assert not log.complete and "no footer" in log.problem


def test_begin_on_a_damaged_log_keeps_exactly_the_earlier_iterations(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write_run(path, range(8), close=False)  # the first attempt dies without a footer...
    data = path.read_bytes()
    path.write_bytes(data[: _last_chunk_end(data) - 7])  # ...in the middle of writing its last chunk
    assert _iterations(read_run(path).records[TOPIC_ITERATION]) == list(range(7))

    _write_run(path, range(5, 10), start=5)  # resumed from a checkpoint at iteration 5
    log = read_run(path)
    assert log.complete and log.problem is None
    assert _iterations(log.records[TOPIC_ITERATION]) == list(range(10))
    assert _iterations(log.records[TOPIC_EPISODE]) == sorted(list(range(10)) * 2)
    assert log.records[TOPIC_ITERATION] == [_iteration_record(i) for i in range(10)]
    assert set(log.metadata) == {"config", "versions", "resume/5"}
    resume = log.metadata["resume/5"]
    assert (resume["kept_records"], resume["dropped_records"]) == ("15", "6")  # 3 records per iteration
    assert resume["previous_log"] == "truncated after 7 complete chunks (no footer)"
    assert not path.with_name("run.mcap.tmp").exists()
    with open(path, "rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))


def test_begin_without_an_earlier_log_says_so(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write_run(path, range(4, 6), start=4)
    log = read_run(path)
    assert _iterations(log.records[TOPIC_ITERATION]) == [4, 5]
    assert log.metadata["resume/4"]["previous_log"] == "missing"


def test_begin_zero_replaces_an_existing_log(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write_run(path, range(6))
    _write_run(path, range(2), start=0)
    assert _iterations(read_run(path).records[TOPIC_ITERATION]) == [0, 1]


def test_begin_on_an_empty_or_header_only_file_starts_fresh(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    for content in (b"", runlog.MCAP_MAGIC[:5], runlog.MCAP_MAGIC + b"\x01\x02"):
        path.write_bytes(content)
        _write_run(path, range(3, 4), start=3)
        assert _iterations(read_run(path).records[TOPIC_ITERATION]) == [3]


def test_interrupted_rewrite_leaves_the_old_log_intact(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "run.mcap"
    _write_run(path, range(6), close=False)
    before = path.read_bytes()
    copied = []
    real_add = McapSink._add

    def failing_add(self: McapSink, *args: Any) -> None:
        if len(copied) == 4:
            raise OSError("disk full")
        copied.append(args)
        real_add(self, *args)

    monkeypatch.setattr(McapSink, "_add", failing_add)
    with pytest.raises(OSError, match="disk full"):
        McapSink(path).begin(5)
    assert path.read_bytes() == before
    assert not path.with_name("run.mcap.tmp").exists()


def test_begin_on_a_garbage_file_refuses_and_keeps_it(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(b"garbage" * 20)
    with pytest.raises(RunLogError, match="not an MCAP file"):
        McapSink(path).begin(3)
    assert path.read_bytes() == b"garbage" * 20


def test_bad_input_is_a_one_line_error(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with pytest.raises(RunLogError, match="flush_seconds"):
        McapSink(path, flush_seconds=-1)
    sink = McapSink(path)
    with pytest.raises(RunLogError, match="before begin"):
        sink.write(TOPIC_ITERATION, {"iteration": 0})
    with pytest.raises(RunLogError, match="start_iteration"):
        sink.begin(-2)
    sink.begin(0)
    with pytest.raises(RunLogError, match="int 'iteration'"):
        sink.write(TOPIC_ITERATION, {"iteration": 1.5})
    with pytest.raises(RunLogError, match="not JSON-serialisable"):
        sink.write(TOPIC_ITERATION, {"iteration": 1, "x": object()})
    with pytest.raises(RunLogError, match="str to str"):
        sink.set_metadata("config", {"seed": 1})
    with pytest.raises(RunLogError, match="called twice"):
        sink.begin(0)
    sink.write(TOPIC_ITERATION, {"iteration": 0})
    sink.close()
    sink.close()  # idempotent
    with pytest.raises(RunLogError, match="after close"):
        sink.write(TOPIC_ITERATION, {"iteration": 1})
    assert _iterations(read_run(path).records[TOPIC_ITERATION]) == [0]


def test_topic_filter_and_iter_topic(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    written = _write_run(path, range(3))
    assert list(read_run(path, topics=[TOPIC_EPISODE]).records) == [TOPIC_EPISODE]
    assert list(iter_topic(path, TOPIC_ITERATION)) == written[TOPIC_ITERATION]
    assert list(iter_topic(path, "no-such-topic")) == []


@pytest.mark.skipif(shutil.which("node") is None, reason="needs node")
def test_the_typescript_reader_check_passes_sink_logs_and_catches_a_log_without_message_indexes() -> None:
    import conftest  # tests/conftest.py: the session-end check over every log the suite writes

    if conftest._ts_reader_missing():
        pytest.skip(conftest._ts_reader_missing())
    # outside the session's tmp_path root, which the session-end check reads: this log is bad on purpose
    with tempfile.TemporaryDirectory() as tmp:
        _check_an_old_and_a_new_log(Path(tmp))


def _check_an_old_and_a_new_log(tmp_path: Path) -> None:
    import conftest

    _write_run(tmp_path / "sink.mcap", range(40))
    # the layout madpo wrote before message indexes: Foxglove's indexed reader refuses it
    with open(tmp_path / "old.mcap", "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD, index_types=IndexType.CHUNK | IndexType.METADATA)
        writer.start()
        schema = writer.register_schema("iteration", "jsonschema", b'{"type":"object"}')
        channel = writer.register_channel("iteration", "json", schema)
        for i in range(40):
            writer.add_message(channel, i + 1, json.dumps({"iteration": i}).encode(), i + 1, i)
        writer.finish()
    checked, failures = conftest.check_logs_with_typescript(tmp_path)
    assert checked == 2
    assert len(failures) == 1 and failures[0].startswith(f"{tmp_path / 'old.mcap'}: ")
    assert "message indexes" in failures[0]
