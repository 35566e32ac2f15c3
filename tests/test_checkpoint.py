"""Checkpoints hold only tensors and plain data and are checked before use.

A crafted checkpoint must not run code on resume, and a damaged one must be refused with one line, not
silently resumed from.
"""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from fake_vec_env import make_fake_vec_env
from madpo_process import run_madpo

import madpo.envs
from madpo import checkpoint
from madpo.config import compose_config
from madpo.run_files import CHECKPOINT_FILE
from madpo.sink import MemorySink
from madpo.train import TrainingError, train_run

TINY = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=200"]


@pytest.fixture
def fake_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)


class _RunsCode:
    """Unpickling this object calls os.system: what a hostile checkpoint would carry."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (os.system, (f"touch {self.marker}",))


def _hostile_body(marker: Path) -> bytes:
    body = io.BytesIO()
    torch.save({"format": 2, "algo": _RunsCode(marker)}, body)
    return body.getvalue()


def test_numpy_arrays_scalars_and_rng_states_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    payload = {
        "physics": rng.normal(size=(2, 5)),
        "steps": np.arange(4, dtype=np.int64),
        "numpy_rng": np.random.get_state(),  # ('MT19937', uint32 array, int, int, float)
        "generator": rng.bit_generator.state,  # nested dict of Python ints wider than 64 bits
        "scalar": np.float32(1.5),
        "tensor": torch.arange(3),
    }
    checkpoint.save(tmp_path / "c.pt", payload)
    back = checkpoint.load(tmp_path / "c.pt")
    np.testing.assert_array_equal(back["physics"], payload["physics"])
    assert back["steps"].dtype == np.int64
    state = back["numpy_rng"]
    assert state[0] == "MT19937" and state[1].dtype == np.uint32
    np.testing.assert_array_equal(state[1], payload["numpy_rng"][1])
    np.random.set_state(state)  # accepted as NumPy's own state
    assert back["generator"] == payload["generator"]
    assert back["scalar"] == 1.5 and torch.equal(back["tensor"], torch.arange(3))


@pytest.mark.parametrize("with_digest", [True, False])
def test_a_checkpoint_that_would_run_code_is_refused_and_runs_nothing(
    tmp_path: Path, with_digest: bool
) -> None:
    marker = tmp_path / "ran"
    body = _hostile_body(marker)
    header = checkpoint.MAGIC + hashlib.sha256(body).hexdigest().encode() + b"\n" if with_digest else b""
    (tmp_path / "c.pt").write_bytes(header + body)
    expected = "holds more than tensors and plain data" if with_digest else "not a madpo checkpoint"
    with pytest.raises(checkpoint.CheckpointError, match=expected):
        checkpoint.load(tmp_path / "c.pt")
    assert not marker.exists()


def test_resuming_a_run_from_a_hostile_checkpoint_runs_nothing_and_says_so_in_one_line(
    tmp_path: Path,
) -> None:
    """Through the command line, as `madpo train --run-dir` on shared results would."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    marker = tmp_path / "ran"
    body = _hostile_body(marker)
    (run_dir / CHECKPOINT_FILE).write_bytes(
        checkpoint.MAGIC + hashlib.sha256(body).hexdigest().encode() + b"\n" + body
    )
    done = run_madpo(["train", *TINY, "--run-dir", str(run_dir)], timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "holds more than tensors and plain data" in lines[0], done.stderr
    assert "Traceback" not in done.stderr
    assert not marker.exists()


def test_flipped_bytes_in_the_tensor_data_are_refused_and_the_file_is_kept(
    tmp_path: Path, fake_env: None
) -> None:
    cfg = compose_config(["algo=happo", *TINY])
    train_run(cfg, tmp_path, MemorySink())
    path = tmp_path / CHECKPOINT_FILE
    data = bytearray(path.read_bytes())
    # the tensor storages sit in the archive's data/ records, well inside the file: change a few low bits
    for offset in range(len(data) // 2, len(data) // 2 + 64, 8):
        data[offset] ^= 0x01
    path.write_bytes(bytes(data))
    longer = compose_config(["algo=happo", *TINY[:-1], "budget.total_steps=400"])
    with pytest.raises(TrainingError, match=r"checkpoint\.pt: damaged \(its SHA-256 does not match"):
        train_run(longer, tmp_path, MemorySink())
    assert path.read_bytes() == bytes(data)


def test_a_truncated_checkpoint_is_refused(tmp_path: Path) -> None:
    checkpoint.save(tmp_path / "c.pt", {"format": 2, "x": torch.zeros(1000)})
    data = (tmp_path / "c.pt").read_bytes()
    (tmp_path / "c.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(checkpoint.CheckpointError, match="damaged"):
        checkpoint.load(tmp_path / "c.pt")
