"""MUJOCO_GL is judged only where rendering happens: a value MuJoCo does not know trains and evaluates
as if unset, and a video asked for under it is one line naming it."""

from __future__ import annotations

import os
from pathlib import Path

from madpo_process import run_madpo

TINY = [
    "algo=happo",
    "env=HalfCheetah-6x1",
    "train.n_envs=2",
    "train.rollout_steps=20",
    "budget.total_steps=40",
    "env.max_episode_steps=25",
]


def test_a_bogus_mujoco_gl_trains_and_evaluates_and_a_video_is_one_line(tmp_path: Path) -> None:
    env = {**os.environ, "MUJOCO_GL": "bogus"}
    run_dir = tmp_path / "run"
    train = run_madpo(["train", *TINY, "--run-dir", str(run_dir)], env=env)
    assert train.returncode == 0, train.stderr
    played = run_madpo(["eval", str(run_dir), "--episodes", "1"], env=env)
    assert played.returncode == 0, played.stderr
    assert "episode 1: return" in played.stdout
    video = tmp_path / "episode.mp4"
    refused = run_madpo(["eval", str(run_dir), "--episodes", "1", "--video", str(video)], env=env)
    assert refused.returncode != 0
    message = (refused.stderr + refused.stdout).strip()
    assert len(message.splitlines()) == 1, message
    assert "MUJOCO_GL='bogus': not an OpenGL backend MuJoCo knows" in message and "Traceback" not in message
    assert not video.exists()


def test_a_known_value_is_left_for_mujoco(monkeypatch) -> None:  # noqa: ANN001
    from madpo import render_backend

    monkeypatch.setattr(render_backend, "_set_aside", None)
    monkeypatch.setenv("MUJOCO_GL", "EGL")
    assert render_backend.problem() is None
    monkeypatch.setenv("MUJOCO_GL", "vulkan")
    assert "MUJOCO_GL='vulkan'" in (render_backend.problem() or "")
    monkeypatch.delenv("MUJOCO_GL")
    assert render_backend.problem() is None
