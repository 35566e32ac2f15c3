"""Checkpoint/resume: a run stopped after a checkpoint and started again equals an uninterrupted run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fake_vec_env import make_fake_vec_env

import madpo.envs
from harness.runlog import read_run
from madpo import checkpoint
from madpo import metrics as M
from madpo.config import compose_config
from madpo.run_files import CHECKPOINT_FILE
from madpo.sink import TOPIC_EPISODE, TOPIC_EVAL, TOPIC_ITERATION, MemorySink
from madpo.train import TrainingError, train_run

TINY = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=600"]
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def fake_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)


def without_timing(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in M.TIMING_FIELDS} for r in records]


class Crash(Exception):
    pass


@pytest.mark.parametrize(
    "algo",
    [
        "happo",
        "mappo",
        "madpo",
        "madpo_released",
        *(f"{name} preset=plain" for name in ("happo", "mappo", "hatrpo", "madpo")),
    ],
)
def test_resume_after_a_crash_equals_an_uninterrupted_run(algo: str, tmp_path: Path, fake_env: None) -> None:
    cfg = compose_config([f"algo={algo.split()[0]}", *algo.split()[1:], *TINY, "log.checkpoint_every=2"])
    whole = MemorySink()
    train_run(cfg, tmp_path / "whole", whole)

    def crash_after_iteration_4(info: dict) -> None:
        if info["iteration"] == 4:  # iterations 0..3 checkpointed; iteration 4 logged but not checkpointed
            raise Crash

    sink = MemorySink()
    with pytest.raises(Crash):
        train_run(cfg, tmp_path / "broken", sink, on_progress=crash_after_iteration_4)
    assert checkpoint.load(tmp_path / "broken" / CHECKPOINT_FILE)["next_iteration"] == 4
    summary = train_run(cfg, tmp_path / "broken", sink)
    assert summary["resumed_from"] == 4
    assert [r[M.ITERATION] for r in sink.records[TOPIC_ITERATION]] == list(range(6))
    assert without_timing(sink.records[TOPIC_ITERATION]) == without_timing(whole.records[TOPIC_ITERATION])
    assert sink.records[TOPIC_EPISODE] == whole.records[TOPIC_EPISODE]
    assert [r[M.ITERATION] for r in sink.records[TOPIC_EVAL]] == [0, 2, 4, 5]  # the smoke budget's schedule
    assert without_timing(sink.records[TOPIC_EVAL]) == without_timing(whole.records[TOPIC_EVAL])


def test_a_finished_run_is_not_trained_again_and_a_longer_budget_extends_it(
    tmp_path: Path, fake_env: None
) -> None:
    sink = MemorySink()
    train_run(compose_config(["algo=happo", *TINY]), tmp_path, sink)
    again = MemorySink()
    assert train_run(compose_config(["algo=happo", *TINY]), tmp_path, again)["resumed_from"] == 6
    assert again.records == {}
    longer = compose_config(["algo=happo", *TINY[:-1], "budget.total_steps=800"])
    train_run(longer, tmp_path, sink)
    assert [r[M.ITERATION] for r in sink.records[TOPIC_ITERATION]] == list(range(8))


def test_resume_with_a_different_config_is_refused(tmp_path: Path, fake_env: None) -> None:
    train_run(compose_config(["algo=happo", *TINY]), tmp_path, MemorySink())
    before = (tmp_path / CHECKPOINT_FILE).read_bytes()
    with pytest.raises(TrainingError, match="different config"):
        train_run(compose_config(["algo=happo", "train.clip=0.1", *TINY]), tmp_path, MemorySink())
    assert (tmp_path / CHECKPOINT_FILE).read_bytes() == before


def test_a_damaged_checkpoint_is_a_clear_error_and_is_kept(tmp_path: Path, fake_env: None) -> None:
    (tmp_path / CHECKPOINT_FILE).write_bytes(b"not a checkpoint")
    with pytest.raises(TrainingError, match=r"checkpoint\.pt: not a madpo checkpoint with a digest"):
        train_run(compose_config(["algo=happo", *TINY]), tmp_path, MemorySink())
    assert (tmp_path / CHECKPOINT_FILE).read_bytes() == b"not a checkpoint"


def _madpo_train(run_dir: Path, overrides: list[str]) -> subprocess.Popen:
    code = "import sys; from harness.cli import main; sys.argv = ['madpo', *sys.argv[1:]]; main()"
    return subprocess.Popen(
        [sys.executable, "-c", code, "train", *overrides, "--run-dir", str(run_dir)],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONHASHSEED": "0"},
    )


def _next_iteration(run_dir: Path) -> int:
    try:
        return checkpoint.load(run_dir / CHECKPOINT_FILE)["next_iteration"]
    except checkpoint.CheckpointError:
        return 0


@pytest.mark.slow
def test_sigkill_then_rerun_equals_an_uninterrupted_run(tmp_path: Path) -> None:
    overrides = [
        "algo=madpo",
        "env=HalfCheetah-6x1",
        "train.n_envs=2",
        "train.rollout_steps=50",
        "budget.total_steps=3000",  # 30 iterations: plenty left to run when it is killed
        "env.max_episode_steps=60",  # episodes finish, so episode records are compared too
        "log.checkpoint_every=1",
        "log.flush_seconds=0.1",
    ]
    whole = _madpo_train(tmp_path / "whole", overrides)
    killed = _madpo_train(tmp_path / "killed", overrides)
    deadline = time.monotonic() + 120
    while _next_iteration(tmp_path / "killed") < 2:
        assert killed.poll() is None, killed.stderr.read().decode()
        assert time.monotonic() < deadline, "no second checkpoint within 120 s"
        time.sleep(0.05)
    killed.send_signal(signal.SIGKILL)
    killed.wait()
    kept = _next_iteration(tmp_path / "killed")
    assert 2 <= kept < 30, "the run finished before it was killed: the test proves nothing"
    rerun = _madpo_train(tmp_path / "killed", overrides)
    assert rerun.wait(timeout=300) == 0, rerun.stderr.read().decode()
    assert whole.wait(timeout=300) == 0, whole.stderr.read().decode()
    a, b = read_run(tmp_path / "whole" / "run.mcap"), read_run(tmp_path / "killed" / "run.mcap")
    assert a.complete and b.complete
    assert [r[M.ITERATION] for r in b.records[TOPIC_ITERATION]] == list(range(30))
    assert without_timing(b.records[TOPIC_ITERATION]) == without_timing(a.records[TOPIC_ITERATION])
    assert b.records[TOPIC_EPISODE] == a.records[TOPIC_EPISODE]
    assert len(b.records[TOPIC_EVAL]) == 16  # every second iteration and the last
    assert without_timing(b.records[TOPIC_EVAL]) == without_timing(a.records[TOPIC_EVAL])
