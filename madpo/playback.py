"""Replay a trained run's policies: the entry `madpo eval` uses.

`evaluate_run(run_dir)` loads the run's resolved config (run_dir/config.yaml) and its policies (the
snapshot kept at an evaluation, run_dir/policies/, or the last checkpoint), plays deterministic episodes
exactly as the trainer's evaluation does (madpo/evaluate.py: mean actions, the evaluation seeds), and
can render copy 0 with MuJoCo's offscreen renderer into a video. Rendering needs an OpenGL backend
chosen before MuJoCo is imported: MUJOCO_GL=egl (or osmesa) on a machine without a display.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from madpo import checkpoint, plugins
from madpo.algos.base import make_actor
from madpo.config import upgrade_config
from madpo.envs.catalog import ScenarioError
from madpo.evaluate import Evaluation, Evaluator, load_policies, saved_policies
from madpo.run_files import CHECKPOINT_FILE, CONFIG_FILE
from madpo.train import env_spec

VIDEO_SIZE = (480, 640)  # height, width


class PlaybackError(RuntimeError):
    """The run cannot be replayed as asked; the message is one line."""


@dataclass
class Playback:
    evaluation: Evaluation
    iteration: int  # the iteration whose policies played (-1: the last checkpoint's, iteration unknown)
    source: Path  # the file the policies came from
    frames: int = 0  # frames written to the video


def _load_config(run_dir: Path) -> DictConfig:
    path = run_dir / CONFIG_FILE
    if not path.is_file():
        raise PlaybackError(
            f"{run_dir}: no {CONFIG_FILE}; give a run directory (made by madpo train or a sweep)"
        )
    try:
        cfg = OmegaConf.load(path)
    except Exception as exc:  # noqa: BLE001 -- any parse failure is the same one-line error
        raise PlaybackError(f"{path}: cannot be parsed ({type(exc).__name__})") from None
    if not isinstance(cfg, DictConfig) or "env" not in cfg or "train" not in cfg:
        raise PlaybackError(f"{path}: not a madpo run config (no env or train section)")
    return upgrade_config(cfg)


def _actor_states(run_dir: Path, iteration: int | None) -> tuple[list[dict[str, Any]], int, Path]:
    """The actors' weights: the snapshot of `iteration`, or the newest snapshot or checkpoint."""
    kept = saved_policies(run_dir)
    try:
        if iteration is not None:
            if iteration not in kept:
                have = ", ".join(str(k) for k in kept) or "none"
                raise PlaybackError(
                    f"{run_dir}: no policies kept for iteration {iteration} (kept: {have}; "
                    "log.keep_checkpoints sets how many)"
                )
            return load_policies(kept[iteration])["actors"], iteration, kept[iteration]
        last = run_dir / CHECKPOINT_FILE
        newest = max(kept) if kept else None
        if last.is_file():
            payload = checkpoint.load(last)
            done = int(payload.get("next_iteration", 0)) - 1
            if newest is None or done >= newest:
                return _checkpoint_actors(payload, last), done, last
        if newest is not None:
            return load_policies(kept[newest])["actors"], newest, kept[newest]
    except checkpoint.CheckpointError as exc:
        raise PlaybackError(str(exc)) from None
    raise PlaybackError(f"{run_dir}: no {CHECKPOINT_FILE} and no kept policies to play")


def _checkpoint_actors(payload: dict[str, Any], path: Path) -> list[dict[str, Any]]:
    algo = payload.get("algo")
    actors = algo.get("actors") if isinstance(algo, dict) else None
    if not isinstance(actors, list):
        raise PlaybackError(f"{path}: holds no actor weights")
    return actors


def evaluate_run(
    run_dir: Path,
    iteration: int | None = None,
    episodes: int | None = None,
    video: Path | None = None,
    fps: float | None = None,
) -> Playback:
    """Play `episodes` (default the run's eval.episodes) deterministic episodes with the run's policies."""
    run_dir = Path(run_dir)
    cfg = _load_config(run_dir)
    states, played, source = _actor_states(run_dir, iteration)
    if episodes is not None and episodes < 1:
        raise PlaybackError(f"--episodes {episodes}: must be at least 1")
    try:
        evaluator = Evaluator(cfg, episodes=episodes)
    except ScenarioError:
        raise PlaybackError(
            f"{run_dir}: its scenario {cfg.env.name!r} is not known here (one a plugin adds needs "
            f"{plugins.ENV_VAR} set as it was for training)"
        ) from None
    try:
        spec = env_spec(evaluator.venv, cfg.train.action_map)
        actors = [make_actor(cfg, spec) for _ in range(spec.n_agents)]
        if len(states) == 1:  # one actor shared by every agent (MAPPO's checkpoint keeps it once)
            states = states * len(actors)
        if len(states) != len(actors):
            raise PlaybackError(f"{source}: holds {len(states)} actors; the run's scenario has {len(actors)}")
        for actor, state in zip(actors, states, strict=True):
            try:
                actor.load_state_dict(state)
            except (RuntimeError, KeyError) as exc:
                first = str(exc).strip().splitlines()[0]
                raise PlaybackError(f"{source}: weights do not fit the run's networks ({first})") from None
        recorder = _VideoRecorder(evaluator.venv, video, fps) if video is not None else None
        try:
            evaluation = evaluator.evaluate(
                actors, max(played, 0), on_step=None if recorder is None else recorder.capture
            )
        finally:
            if recorder is not None:
                recorder.close()
        return Playback(evaluation, played, source, 0 if recorder is None else recorder.frames)
    finally:
        evaluator.close()


class _VideoRecorder:
    """Copy 0 of a vector env rendered after every step into an MP4, following the robot's root body."""

    def __init__(self, venv: Any, path: Path, fps: float | None):
        import imageio.v2 as imageio
        import mujoco

        self.venv, self.frames = venv, 0
        model = venv.model
        try:
            self.renderer = mujoco.Renderer(model, *VIDEO_SIZE)
        except Exception as exc:  # noqa: BLE001 -- no OpenGL backend: one line that says what to set
            raise PlaybackError(
                f"cannot render ({type(exc).__name__}: {exc}); set MUJOCO_GL=egl or osmesa and install its "
                "library (Debian: libegl1 libegl-mesa0, or libosmesa6)"
            ) from None
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.camera.trackbodyid = 1 if model.nbody > 1 else 0
        # the MuJoCo robots are 1-2 m long; model.stat.extent also spans the floor plane
        self.camera.distance = min(3.5, float(model.stat.extent))
        self.camera.elevation = -20.0
        step_seconds = float(model.opt.timestep) * int(venv.frame_skip)
        rate = fps if fps is not None else 1.0 / step_seconds
        path.parent.mkdir(parents=True, exist_ok=True)
        self.writer = imageio.get_writer(path, fps=rate, codec="libx264", quality=5, macro_block_size=16)

    def capture(self) -> None:
        self.renderer.update_scene(self.venv.datas[0], camera=self.camera)
        self.writer.append_data(np.asarray(self.renderer.render()))
        self.frames += 1

    def close(self) -> None:
        self.writer.close()
        self.renderer.close()
