"""The live views of a run beside run.mcap: metrics.csv / eval.csv (harness/csvlog.py), a W&B run
(harness/wandb_log.py, read back from its offline files) and TensorBoard's tags (not doubled)."""

from __future__ import annotations

import csv
import struct
from pathlib import Path

import pytest

import madpo.envs
from harness.csvlog import CsvSink
from harness.tensorboard import TeeSink, scalars
from madpo.config import compose_config
from madpo.sink import TOPIC_EPISODE, TOPIC_EVAL, TOPIC_ITERATION, MemorySink
from tests.fake_vec_env import make_fake_vec_env

TINY = [
    "budget=smoke",
    "budget.total_steps=400",
    "train.n_envs=2",
    "train.rollout_steps=50",
    "eval.episodes=1",
]


@pytest.fixture
def fake_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def _train(run_dir: Path, *sinks) -> MemorySink:
    from madpo.train import train_run

    memory = MemorySink()
    train_run(compose_config(["algo=happo", *TINY]), run_dir, TeeSink(memory, *sinks))
    return memory


def test_metrics_csv_holds_every_iteration_record_as_it_goes(tmp_path: Path, fake_env: None) -> None:
    memory = _train(tmp_path, CsvSink(tmp_path))
    for topic, name in ((TOPIC_ITERATION, "metrics.csv"), (TOPIC_EVAL, "eval.csv")):
        rows = _rows(tmp_path / name)
        records = memory.records[topic]
        assert len(rows) == len(records) > 0
        assert list(rows[0]) == list(records[0])  # the columns are the metric names
        for row, record in zip(rows, records, strict=True):
            for key, value in record.items():
                if value is None:
                    assert row[key] == ""
                else:
                    assert float(row[key]) == float(value), key  # floats round-trip exactly
    assert not (tmp_path / "episode.csv").exists()


def test_csv_rows_are_flushed_widened_and_dropped_on_resume(tmp_path: Path) -> None:
    sink = CsvSink(tmp_path)
    sink.begin(0)
    sink.write(TOPIC_ITERATION, {"iteration": 0, "env_steps": 10, "loss": 0.5})
    # flushed: readable while the sink is open, before flush() or close()
    assert _rows(tmp_path / "metrics.csv") == [{"iteration": "0", "env_steps": "10", "loss": "0.5"}]
    sink.write(TOPIC_ITERATION, {"iteration": 1, "env_steps": 20, "loss": 0.25, "ret": None, "kl": 1e-3})
    sink.write(TOPIC_ITERATION, {"iteration": 2, "env_steps": 30, "loss": 0.125, "ret": -1.5, "kl": 0.0})
    sink.write(TOPIC_EPISODE, {"iteration": 2, "return": 3.0})
    sink.close()
    rows = _rows(tmp_path / "metrics.csv")
    assert list(rows[0]) == ["iteration", "env_steps", "loss", "ret", "kl"]
    assert [r["ret"] for r in rows] == ["", "", "-1.5"] and rows[0]["kl"] == ""
    resumed = CsvSink(tmp_path)
    resumed.begin(2)  # the interrupted attempt's iteration 2 is dropped
    resumed.write(TOPIC_ITERATION, {"iteration": 2, "env_steps": 30, "loss": 0.1, "ret": -1.0, "kl": 0.0})
    resumed.close()
    assert [r["loss"] for r in _rows(tmp_path / "metrics.csv")] == ["0.5", "0.25", "0.1"]
    fresh = CsvSink(tmp_path)
    fresh.begin(0)
    fresh.close()
    assert not (tmp_path / "metrics.csv").exists()


def test_tensorboard_tags_are_not_doubled() -> None:
    tags = scalars(TOPIC_EVAL, {"iteration": 2, "env_steps": 9, "eval/return": 1.5, "time/eval": 0.1})
    assert tags == {"eval/return": 1.5, "eval/time/eval": 0.1}
    assert scalars(TOPIC_ITERATION, {"loss/policy": 0.5}) == {"iteration/loss/policy": 0.5}


def _wandb_records(path: Path):
    """The protobuf records of a .wandb file (a LevelDB-style log of 32 KiB blocks after a 7-byte header,
    each piece with a 7-byte header: CRC, length, type FULL=1 / FIRST=2 / MIDDLE=3 / LAST=4)."""
    from wandb.proto import wandb_internal_pb2

    data = path.read_bytes()
    ident, _, _ = struct.unpack("<4sHB", data[:7])
    assert ident == b":W&B"
    pos, block, pending = 7, 32768, b""
    while pos + 7 <= len(data):
        left = block - pos % block
        _, length, kind = struct.unpack("<IHB", data[pos : pos + 7]) if left >= 7 else (0, 0, 0)
        if left < 7 or (kind == 0 and length == 0):
            pos += left
            continue
        pending += data[pos + 7 : pos + 7 + length]
        pos += 7 + length
        if kind in (1, 4):
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pending)
            pending = b""
            yield record


def read_wandb_offline_run(offline: Path) -> tuple[object, list[dict[str, str]], list[int]]:
    """One offline run directory's run record, history rows ({key: JSON value}) and exit codes."""
    (log,) = offline.glob("run-*.wandb")
    runs, history, exits = [], [], []
    for record in _wandb_records(log):
        kind = record.WhichOneof("record_type")
        if kind == "run":
            runs.append(record.run)
        elif kind == "history":
            history.append(
                {item.key or "/".join(item.nested_key): item.value_json for item in record.history.item}
            )
        elif kind == "exit":
            exits.append(record.exit.exit_code)
    (run,) = runs
    return run, history, exits


def test_wandb_offline_run_holds_name_group_config_and_metrics(
    tmp_path: Path, fake_env: None, monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest
) -> None:
    wandb = pytest.importorskip("wandb")
    from harness.runner import _CellSink
    from harness.wandb_log import WandbSink

    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path / "wb"))
    monkeypatch.setenv("WANDB_SILENT", "true")
    wandb.teardown()  # W&B keeps the settings of a process's first run; this test's WANDB_DIR is a new one
    request.addfinalizer(wandb.teardown)
    (tmp_path / "wb").mkdir()
    run_dir = tmp_path / "happo_s1_abc"
    cell = {"sweep": "demo-sweep", "cell_id": "happo_HalfCheetah-6x1_s1_abc"}  # as run_cell adds them
    wandb_sink = WandbSink(run_dir)
    memory = MemorySink()
    from madpo.train import train_run

    train_run(compose_config(["algo=happo", *TINY]), run_dir, _CellSink(TeeSink(memory, wandb_sink), cell))
    wandb_sink.close()
    (offline,) = (tmp_path / "wb" / "wandb").glob("offline-run-*")
    run, history, exits = read_wandb_offline_run(offline)
    assert (run.display_name, run.run_group, run.project) == (cell["cell_id"], "demo-sweep", "madpo")
    config = {item.key: item.value_json for item in run.config.update}
    assert '"happo"' in config["algo"] and '"HalfCheetah-6x1"' in config["env"]
    evals = [h for h in history if "eval/return" in h]
    assert len(evals) == len(memory.records[TOPIC_EVAL]) > 0
    assert [float(h["eval/return"]) for h in evals] == [r["eval/return"] for r in memory.records[TOPIC_EVAL]]
    steps = {int(h["_step"]) for h in history if "iteration/loss/policy" in h}
    assert steps == {r["env_steps"] for r in memory.records[TOPIC_ITERATION]}
    assert exits == [0]
