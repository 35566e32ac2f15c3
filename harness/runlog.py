"""The crash-safe MCAP run log: `McapSink` writes a run's metrics, `read_run` reads them back.

Every topic is one JSON-schema channel of JSON messages in zstd chunks. A chunk is closed at least
every `flush_seconds` (checked on each write) and at every `flush()`, so a writer killed with SIGKILL
loses at most the chunk it held in memory, and the file can be read while it is being written.

A file whose writer died has no footer; `read_run` then reads it linearly and keeps everything up to
the first incomplete or damaged record (docs/stack.md, MCAP section, describes the reader's behaviour).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import os
import struct
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer

from harness import runstate

ITERATION_FIELD = "iteration"
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
MCAP_MAGIC = b"\x89MCAP0\r\n"
# A chunk also closes when its uncompressed size passes this, whatever the timer says.
CHUNK_SIZE = 256 * 1024

# Every index, message indexes included: viewers (Foxglove's McapIndexedReader, `mcap cat`) seek through
# them and refuse a chunk index without them. This module's reader reads chunks whole and skips them.
_INDEX_TYPES = IndexType.ALL

# What a truncated or damaged file raises inside the mcap reader.
_END_OF_DATA = (
    EndOfFile,
    McapError,
    struct.error,
    zstandard.ZstdError,
    CRCValidationError,
    UnicodeDecodeError,
    OverflowError,  # a damaged length field too large to be a size
    ValueError,
    KeyError,
)


class RunLogError(Exception):
    """A run log that cannot be written or has nothing recoverable; the message is one line."""


@dataclass
class RunLog:
    """What `read_run` recovered from one MCAP file."""

    records: dict[str, list[dict[str, Any]]] = field(default_factory=dict)  # topic -> records in write order
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)  # a name written twice: the last wins
    complete: bool = False  # footer and closing magic present: the writer called close()
    problem: str | None = None  # one line: what was damaged and what was recovered


@dataclass
class _Scan:
    """One linear pass over a file: messages with their timing, metadata, schemas, where it stopped."""

    messages: list[tuple[str, int, bytes]]  # (topic, log_time, JSON data) in file order
    metadata: list[tuple[str, dict[str, str]]]
    schemas: dict[str, bytes]  # topic -> JSON schema
    chunks: int
    complete: bool
    damage: str | None  # why reading stopped before the footer, or None


class _StrictBytes(io.BytesIO):
    """BytesIO whose short reads raise EndOfFile, so a record cut by truncation is never returned
    half-read (the mcap reader accepts a short read as long as it is not empty)."""

    def read(self, size: int | None = -1) -> bytes:
        data = super().read(size)
        if size is not None and size >= 0 and len(data) < size:
            raise EndOfFile()
        return data


_SKIPPED = object()  # what _StrictStreamReader returns for a record it skips


class _StrictStreamReader(StreamReader):
    """mcap's StreamReader, except that a record of unknown type is damage, not something to skip:
    this writer writes none, and a flipped opcode would otherwise drop a chunk without a word."""

    def _read_record(self, opcode: int, length: int) -> Any:
        if opcode == Opcode.MESSAGE_INDEX:
            # Redundant for a front-to-back read (the chunk holds the messages, its CRC guards them), and
            # parsing one costs more than the chunk: skip its bytes (a cut one still reads as truncation).
            self._stream.read(length)
            return _SKIPPED
        record = super()._read_record(opcode, length)
        if record is None:
            raise McapError(f"unknown record opcode {opcode:#04x}")
        return record


def _scan(path: Path, topics: frozenset[str] | None = None, allow_no_header: bool = False) -> _Scan:
    """Read `path` front to back with mcap's StreamReader, stopping at the first incomplete record.

    `allow_no_header`: an empty file or one cut inside its header (a writer killed as it started) reads
    as an empty log instead of raising.
    """
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise RunLogError(f"{path}: no such run log") from None
    except OSError as exc:
        raise RunLogError(f"{path}: cannot read run log ({exc.strerror or exc})") from None
    if not data.startswith(MCAP_MAGIC[: len(data)]):
        raise RunLogError(f"{path}: not an MCAP file (bad magic bytes)")
    if allow_no_header and len(data) <= len(MCAP_MAGIC):
        return _Scan([], [], {}, 0, False, "empty")
    if not data:
        raise RunLogError(f"{path}: run log is empty")
    if len(data) < len(MCAP_MAGIC):
        raise RunLogError(f"{path}: run log is truncated inside its magic bytes ({len(data)} bytes)")

    channels: dict[int, Channel] = {}
    schemas_by_id: dict[int, Schema] = {}
    messages: list[tuple[str, int, bytes]] = []
    metadata: list[tuple[str, dict[str, str]]] = []
    chunks = sequence = 0
    saw_header = footer = complete = False
    damage: str | None = None
    # emit_chunks: decode each chunk here, so chunks are counted and a damaged one ends the pass whole.
    reader = _StrictStreamReader(_StrictBytes(data), emit_chunks=True, validate_crcs=False)
    # One decompressor for the file: zstandard.decompress() builds a new one per chunk, which costs more
    # than decompressing a small chunk.
    decompressor = zstandard.ZstdDecompressor()
    try:
        for record in reader.records:
            saw_header = True
            if isinstance(record, Chunk):
                if record.compression == "zstd":
                    # The frame states its size; a damaged size field must not become a huge allocation.
                    if zstandard.frame_content_size(record.data) != record.uncompressed_size:
                        raise McapError("chunk size does not match its zstd frame")
                    record = dataclasses.replace(
                        record, compression="", data=decompressor.decompress(record.data)
                    )
                chunk_messages: list[tuple[str, int, bytes]] = []
                # breakup_chunk checks the chunk's CRC: a flipped bit must not become a wrong number.
                for inner in breakup_chunk(record, validate_crc=True):
                    if isinstance(inner, Message):
                        # McapSink numbers messages 0, 1, 2, ...: a gap means a chunk went missing.
                        if inner.sequence != sequence:
                            raise McapError(f"message {sequence} is missing")
                        sequence += 1
                        channel = channels[inner.channel_id]
                        if topics is None or channel.topic in topics:
                            chunk_messages.append((channel.topic, inner.log_time, inner.data))
                    elif isinstance(inner, Channel):
                        channels[inner.id] = inner
                    elif isinstance(inner, Schema):
                        schemas_by_id[inner.id] = inner
                messages.extend(chunk_messages)
                chunks += 1
            elif isinstance(record, Metadata):
                metadata.append((record.name, record.metadata))
            elif isinstance(record, Channel):
                channels.setdefault(record.id, record)
            elif isinstance(record, Schema):
                schemas_by_id.setdefault(record.id, record)
            elif isinstance(record, Footer):
                footer = True
        complete = footer
    except _END_OF_DATA as exc:
        at = f"after {chunks} complete chunks"
        truncated = isinstance(exc, EndOfFile | struct.error)
        if footer:
            damage = "truncated in the closing magic bytes"
        elif not saw_header:
            damage = "truncated inside its header" if truncated else f"damaged header ({type(exc).__name__})"
        elif truncated:
            damage = f"truncated {at} (no footer)"
        else:
            damage = f"damaged {at} ({type(exc).__name__}: {' '.join(str(exc).split())[:80]})"
    if not saw_header:
        if allow_no_header and damage == "truncated inside its header":
            return _Scan([], [], {}, 0, False, damage)
        raise RunLogError(f"{path}: not a readable MCAP file: {damage}")
    schemas = {
        channel.topic: schemas_by_id[channel.schema_id].data
        for channel in channels.values()
        if channel.schema_id in schemas_by_id
    }
    return _Scan(messages, metadata, schemas, chunks, complete, damage)


def read_run(path: Path, topics: Iterable[str] | None = None) -> RunLog:
    """Read one run log: everything complete, from a finished, crashed or still-running writer.

    `topics` limits which topics are decoded (all by default). Raises RunLogError (one line naming the
    file) only when the file is missing, empty, not MCAP, or has not even a whole header.
    """
    path = Path(path)
    scan = _scan(path, None if topics is None else frozenset(topics))
    records: dict[str, list[dict[str, Any]]] = {}
    by_topic: dict[str, list[bytes]] = {}
    for topic, _, data in scan.messages:
        datas = by_topic.get(topic)
        if datas is None:
            datas = by_topic[topic] = []
        datas.append(data)
    skipped = 0
    for topic, datas in by_topic.items():
        records[topic], bad = _decode_records(datas)
        skipped += bad
    count = len(scan.messages) - skipped
    problem = None
    if scan.damage is not None:
        problem = f"{path.name}: {scan.damage}; recovered {count} records"
    elif not scan.complete:
        problem = f"{path.name}: no footer; recovered {count} records"
    if skipped:
        problem = f"{problem or path.name}; skipped {skipped} messages that were not JSON objects"
    return RunLog(records=records, metadata=dict(scan.metadata), complete=scan.complete, problem=problem)


def _decode_records(datas: list[bytes]) -> tuple[list[dict[str, Any]], int]:
    """Decode JSON messages: one json.loads over the whole topic (a third of the cost of one call per
    message), falling back to one call per message when any of them is not a JSON object."""
    try:
        records = json.loads(b"[" + b",".join(datas) + b"]")
        if len(records) == len(datas) and all(type(r) is dict for r in records):
            return records, 0
    except ValueError:
        pass
    records = []
    for data in datas:
        try:
            record = json.loads(data)
        except ValueError:
            continue
        if isinstance(record, dict):
            records.append(record)
    return records, len(datas) - len(records)


def iter_topic(path: Path, topic: str) -> Iterator[dict[str, Any]]:
    """The records of one topic, in write order (decodes only that topic)."""
    yield from read_run(path, [topic]).records.get(topic, [])


def _schema_for(topic: str, record: dict[str, Any]) -> bytes:
    """A JSON Schema of the record object, listing the fields of the topic's first record."""
    properties: dict[str, Any] = {}
    for key, value in record.items():
        if isinstance(value, bool):
            kind = "boolean"
        elif isinstance(value, int):
            kind = "integer"
        elif isinstance(value, float):
            kind = "number"
        elif isinstance(value, str):
            kind = "string"
        else:
            continue
        # Integers stay integers; everything else may be missing (null) in some records.
        properties[key] = {"type": kind} if key == ITERATION_FIELD else {"type": [kind, "null"]}
    schema = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": topic,
        "type": "object",
        "properties": properties,
        "required": [ITERATION_FIELD],
        "additionalProperties": True,
    }
    return json.dumps(schema, sort_keys=True).encode()


def _finite_or_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_none(v) for v in value]
    return value


def _json_default(value: Any) -> Any:
    # numpy and torch scalars (np.float32 is not a float subclass) and small arrays.
    if hasattr(value, "item") and getattr(value, "ndim", 0) == 0:
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def _encode(record: dict[str, Any]) -> bytes:
    """Strict JSON: NaN and inf become null (plain json would write the non-standard NaN token)."""
    try:
        return json.dumps(record, separators=(",", ":"), allow_nan=False, default=_json_default).encode()
    except ValueError:
        return json.dumps(
            _finite_or_none(record), separators=(",", ":"), allow_nan=False, default=_json_default
        ).encode()


class McapSink:
    """A MetricSink writing one crash-safe MCAP file (see the module docstring).

    Nothing touches the file until `begin()`; metadata set before then is written at `begin()`.
    """

    def __init__(self, path: Path, flush_seconds: float = 2.0) -> None:
        if not (isinstance(flush_seconds, int | float) and flush_seconds >= 0):
            raise RunLogError(f"{path}: flush_seconds must be a number >= 0, got {flush_seconds!r}")
        self.path = Path(path)
        self.flush_seconds = float(flush_seconds)
        self._file: io.BufferedWriter | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._pending_metadata: list[tuple[str, dict[str, str]]] = []
        self._sequence = 0
        self._last_time_ns = 0
        self._chunk_opened: float | None = None  # monotonic time of the first record of the open chunk
        self._closed = False

    # -- MetricSink --------------------------------------------------------------------------------

    def begin(self, start_iteration: int) -> None:
        """Open the log, keeping an earlier attempt's records with iteration < start_iteration.

        The kept records are copied into `<path>.tmp`, which then atomically replaces `path`; the old
        file is untouched until the copy is complete and fsynced.
        """
        if self._writer is not None or self._closed:
            raise RunLogError(f"{self.path}: begin() called twice")
        if isinstance(start_iteration, bool) or not isinstance(start_iteration, int) or start_iteration < 0:
            raise RunLogError(f"{self.path}: start_iteration must be an int >= 0, got {start_iteration!r}")
        kept = self._recover(start_iteration)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # A unique temporary name, created with O_EXCL: a file or link planted beside the log is never
        # written through.
        fd, tmp = runstate.create_temp(self.path)
        file = os.fdopen(fd, "wb")
        try:
            self._file = file
            self._writer = Writer(
                file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD, index_types=_INDEX_TYPES
            )
            self._writer.start(profile="", library="madpo-runlog")
            if kept is not None:
                self._copy_earlier_attempt(kept, start_iteration)
            for name, data in self._pending_metadata:
                self._writer.add_metadata(name, data)
            self._pending_metadata.clear()
            self._sync()
            os.replace(tmp, self.path)
        except BaseException as exc:
            self._writer = None
            self._file = None
            with contextlib.suppress(OSError):
                file.close()
            tmp.unlink(missing_ok=True)
            if isinstance(exc, OSError):
                raise runstate.with_filename(exc, self.path) from None
            raise
        _fsync_dir(self.path.parent)

    def write(self, topic: str, record: dict[str, Any]) -> None:
        if self._writer is None:
            raise RunLogError(f"{self.path}: write() before begin() or after close()")
        iteration = record.get(ITERATION_FIELD)
        if isinstance(iteration, bool) or not isinstance(iteration, int):
            raise RunLogError(
                f"{self.path}: record on topic {topic!r} needs an int {ITERATION_FIELD!r} field, "
                f"got {iteration!r}"
            )
        try:
            data = _encode(record)
        except TypeError as exc:
            raise RunLogError(
                f"{self.path}: record on topic {topic!r} at iteration {iteration}: {exc}"
            ) from None
        with self._naming_the_file():
            if topic not in self._channels:
                self._add(topic, data, None, _schema_for(topic, record))
            else:
                self._add(topic, data, None, None)
            now = time.monotonic()
            if self._chunk_opened is None:
                self._chunk_opened = now
            if now - self._chunk_opened >= self.flush_seconds:
                self._end_chunk()

    def set_metadata(self, name: str, data: dict[str, str]) -> None:
        bad = [key for key, value in data.items() if not (isinstance(key, str) and isinstance(value, str))]
        if not isinstance(name, str) or bad:
            raise RunLogError(f"{self.path}: metadata {name!r} must map str to str; bad keys: {bad}")
        if self._closed:
            raise RunLogError(f"{self.path}: set_metadata() after close()")
        if self._writer is None:
            self._pending_metadata.append((name, dict(data)))
        else:
            with self._naming_the_file():
                self._writer.add_metadata(name, dict(data))
                self._file.flush()  # metadata sits outside chunks: hand it to the OS now

    def flush(self) -> None:
        """Close the open chunk and fsync: every record written so far survives a crash."""
        if self._writer is not None:
            with self._naming_the_file():
                self._sync()

    def close(self) -> None:
        """Write the summary and footer and fsync; the file then reads with mcap's seeking reader."""
        if self._writer is None:
            self._closed = True
            return
        writer, file = self._writer, self._file
        self._writer = self._file = None
        self._closed = True
        try:
            with self._naming_the_file():
                writer.finish()
                file.flush()
                os.fsync(file.fileno())
        finally:
            with contextlib.suppress(OSError):
                file.close()  # a close that fails again (a full disk) adds nothing to the first error

    def __enter__(self) -> McapSink:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- internals -----------------------------------------------------------------------------------

    @contextlib.contextmanager
    def _naming_the_file(self) -> Iterator[None]:
        """An OSError from writing the open log (a full disk) names the log's path."""
        try:
            yield
        except OSError as exc:
            raise runstate.with_filename(exc, self.path) from None

    def _recover(self, start_iteration: int) -> _Scan | None:
        """The earlier attempt's log, when one must be kept (start_iteration > 0 and a file exists)."""
        if start_iteration == 0:
            return None
        if not self.path.exists():
            return _Scan([], [], {}, 0, False, "missing")
        return _scan(self.path, allow_no_header=True)

    def _copy_earlier_attempt(self, kept: _Scan, start_iteration: int) -> None:
        """Copy the records before start_iteration and the metadata (except names about to be set again),
        and note the resume in metadata "resume/<start_iteration>", since the report should know."""
        renewed = {name for name, _ in self._pending_metadata}
        for name, data in kept.metadata:
            if name not in renewed:
                self._writer.add_metadata(name, data)
        copied = 0
        for topic, log_time, data in kept.messages:
            if _iteration_of(data) < start_iteration:
                self._add(topic, data, log_time, kept.schemas.get(topic))
                copied += 1
        previous = "complete" if kept.complete else (kept.damage or "no footer")
        note = {
            "start_iteration": str(start_iteration),
            "kept_records": str(copied),
            "dropped_records": str(len(kept.messages) - copied),
            "previous_log": previous,
        }
        self._writer.add_metadata(f"resume/{start_iteration}", note)

    def _add(self, topic: str, data: bytes, log_time: int | None, schema: bytes | None) -> None:
        writer = self._writer
        channel_id = self._channels.get(topic)
        if channel_id is None:
            schema_id = writer.register_schema(topic, SCHEMA_ENCODING, schema or b'{"type":"object"}')
            channel_id = self._channels[topic] = writer.register_channel(topic, MESSAGE_ENCODING, schema_id)
        if log_time is None:
            # Strictly increasing even when the clock stalls or steps back.
            log_time = max(time.time_ns(), self._last_time_ns + 1)
        self._last_time_ns = max(self._last_time_ns, log_time)
        writer.add_message(channel_id, log_time, data, log_time, self._sequence)
        self._sequence += 1

    def _end_chunk(self) -> None:
        self._writer.flush()  # ends the chunk and hands the bytes to the OS: a SIGKILL keeps them
        self._chunk_opened = None

    def _sync(self) -> None:
        self._end_chunk()
        os.fsync(self._file.fileno())


def _iteration_of(data: bytes) -> float:
    """A message's iteration; a message without one (not written by McapSink) sorts after every run."""
    try:
        iteration = json.loads(data).get(ITERATION_FIELD)
    except (ValueError, AttributeError):
        return math.inf
    return iteration if isinstance(iteration, int) and not isinstance(iteration, bool) else math.inf


def _fsync_dir(directory: Path) -> None:
    """Make a rename durable (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
