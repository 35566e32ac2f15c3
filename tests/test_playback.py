"""`madpo eval`: a run's kept policies replay its logged evaluations; videos have real frames."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fake_vec_env import make_fake_vec_env
from madpo_process import run_madpo

import madpo.envs
from madpo import metrics as M
from madpo.config import compose_config, to_yaml
from madpo.evaluate import policy_path, saved_policies
from madpo.playback import PlaybackError, evaluate_run
from madpo.sink import TOPIC_EVAL, MemorySink
from madpo.train import train_run

TINY = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=600"]


@pytest.fixture
def fake_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)


def trained(run_dir: Path, *overrides: str) -> MemorySink:
    cfg = compose_config([*TINY, "eval.interval=1", *overrides])
    run_dir.mkdir(parents=True)
    (run_dir / "config.yaml").write_text(to_yaml(cfg))  # as madpo train and the sweep runner write it
    sink = MemorySink()
    train_run(cfg, run_dir, sink)
    return sink


@pytest.mark.parametrize("algo", ["happo", "mappo"])
def test_kept_policies_replay_the_evaluations_the_run_logged(
    algo: str, tmp_path: Path, fake_env: None
) -> None:
    sink = trained(tmp_path / "run", f"algo={algo}", "log.keep_checkpoints=3")
    assert list(saved_policies(tmp_path / "run")) == [3, 4, 5]  # the newest three evaluations
    logged = {r[M.ITERATION]: r[M.EVAL_RETURN] for r in sink.records[TOPIC_EVAL]}
    for iteration in (3, 5):
        played = evaluate_run(tmp_path / "run", iteration=iteration)
        assert played.iteration == iteration
        assert np.mean(played.evaluation.returns) == pytest.approx(logged[iteration], rel=1e-12)
    last = evaluate_run(tmp_path / "run")  # default: the last checkpoint (iteration 5)
    assert last.iteration == 5 and last.source.name == "checkpoint.pt"
    assert np.mean(last.evaluation.returns) == pytest.approx(logged[5], rel=1e-12)
    assert len(evaluate_run(tmp_path / "run", episodes=3).evaluation.returns) == 3


def test_playback_errors_are_one_line_and_name_what_is_wrong(tmp_path: Path, fake_env: None) -> None:
    trained(tmp_path / "run", "algo=happo", "log.keep_checkpoints=2")
    with pytest.raises(PlaybackError, match=r"no policies kept for iteration 1 \(kept: 4, 5; log\.keep_"):
        evaluate_run(tmp_path / "run", iteration=1)
    with pytest.raises(PlaybackError, match="--episodes 0: must be at least 1"):
        evaluate_run(tmp_path / "run", episodes=0)
    policy_path(tmp_path / "run", 4).write_bytes(b"madpo-checkpoint sha256=00\nxx")
    with pytest.raises(PlaybackError, match=r"iteration_000004\.pt: damaged"):
        evaluate_run(tmp_path / "run", iteration=4)
    with pytest.raises(PlaybackError, match="no config.yaml; give a run directory"):
        evaluate_run(tmp_path)
    (tmp_path / "bare").mkdir()
    (tmp_path / "bare" / "config.yaml").write_text(to_yaml(compose_config(TINY)))
    with pytest.raises(PlaybackError, match="no checkpoint.pt and no kept policies to play"):
        evaluate_run(tmp_path / "bare")


def test_no_policies_are_kept_when_asked_for_none(tmp_path: Path, fake_env: None) -> None:
    trained(tmp_path / "run", "algo=happo", "log.keep_checkpoints=0")
    assert saved_policies(tmp_path / "run") == {}


@pytest.mark.slow
def test_eval_renders_a_video_of_real_frames(tmp_path: Path) -> None:
    """The command line end to end on HalfCheetah: a short run, then `madpo eval --video`. MuJoCo renders
    offscreen with EGL (Mesa's, on these machines), so this needs no display and no GPU."""
    run_dir = tmp_path / "run"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    env.pop("DISPLAY", None)
    overrides = [
        "algo=happo",
        "env=HalfCheetah-6x1",
        "train.n_envs=2",
        "train.rollout_steps=20",
        "budget.total_steps=40",
        "env.max_episode_steps=25",
    ]
    train = run_madpo(["train", *overrides, "--run-dir", str(run_dir)], env=env)
    assert train.returncode == 0, train.stderr
    video = tmp_path / "episode.mp4"
    played = run_madpo(["eval", str(run_dir), "--episodes", "1", "--video", str(video)], env=env)
    assert played.returncode == 0, played.stderr
    assert "episode 1: return" in played.stdout and "length 25" in played.stdout
    assert f"wrote {video}: 25 frames" in played.stdout
    assert all(ch.isascii() for ch in played.stdout)  # no progress bar glyphs off a terminal
    import imageio.v2 as imageio

    reader = imageio.get_reader(video)  # its len() is inf: list(reader) would try to preallocate that
    frames = np.stack([frame for frame in reader])  # noqa: C416
    assert frames.shape == (25, 480, 640, 3)
    assert all(frame.std() > 20 for frame in frames)  # a floor, a sky and a robot, not one flat colour
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 0.5  # the robot moved
    # --shadows draws the same frames with the robot's shadow on the floor: some pixels much darker,
    # none much lighter
    shadowed = tmp_path / "shadowed.mp4"
    played = run_madpo(
        ["eval", str(run_dir), "--episodes", "1", "--video", str(shadowed), "--shadows"], env=env
    )
    assert played.returncode == 0, played.stderr
    darker = frames[0].astype(int) - next(iter(imageio.get_reader(shadowed))).astype(int)
    # (both videos are lossy: a few pixels differ either way at edges, the shadow only one way)
    darkened, lightened = (darker.max(axis=-1) > 40).sum(), (darker.min(axis=-1) < -40).sum()
    assert darkened > 500 and lightened < darkened / 10
    # a video path that cannot be written is one line naming it, not ffmpeg's command line
    for unwritable in ("/proc/x.mp4", str(tmp_path / "episode.mp4" / "inside.mp4")):
        refused = run_madpo(["eval", str(run_dir), "--episodes", "1", "--video", unwritable], env=env)
        assert refused.returncode != 0 and "ffmpeg" not in refused.stderr.lower(), refused.stderr
        lines = refused.stderr.strip().splitlines()
        assert len(lines) == 1 and unwritable in lines[0] and "cannot write it" in lines[0], refused.stderr


def test_video_progress_off_a_terminal_is_plain_lines(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from harness.commands import eval as eval_command

    monkeypatch.setattr(eval_command, "PLAIN_PROGRESS_SECONDS", 0.0)
    with eval_command._FrameProgress(tmp_path / "a.mp4") as on_frame:
        for frame in range(1, 4):
            on_frame(frame, 1000)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3 and lines[-1].startswith(f"video {tmp_path / 'a.mp4'}: 3/1000 frames (0%), ")
    assert lines[-1].endswith(" frames/s") and all(line.isascii() for line in lines)
    with eval_command._FrameProgress(None) as on_frame:  # no video: no progress
        assert on_frame is None


def test_the_fast_render_settings_change_only_the_renderer() -> None:
    from madpo.playback import FAST, ORIGINAL, SHADOWED

    assert ORIGINAL.shadows and ORIGINAL.shadow_size is None and ORIGINAL.multisamples is None
    assert ORIGINAL.reflection and not FAST.reflection and not FAST.shadows and FAST.multisamples == 0
    assert replace(FAST, shadows=True) == SHADOWED  # --shadows changes nothing else


def test_shadows_without_a_video_is_one_line(tmp_path: Path) -> None:
    refused = run_madpo(["eval", str(tmp_path), "--shadows"])
    lines = refused.stderr.strip().splitlines()
    assert refused.returncode != 0 and len(lines) == 1 and "--shadows: only with --video" in lines[0]
