"""Replay a trained run's policies: the entry `madpo eval` uses.

`evaluate_run(run_dir)` loads the run's resolved config (run_dir/config.yaml) and its policies (the
snapshot kept at an evaluation, run_dir/policies/, or the last checkpoint), plays deterministic episodes
exactly as the trainer's evaluation does (madpo/evaluate.py: mean actions, the evaluation seeds), and
can render copy 0 with MuJoCo's offscreen renderer into a video. Rendering needs an OpenGL backend
chosen before MuJoCo is imported: MUJOCO_GL=egl (or osmesa) on a machine without a display.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from madpo import checkpoint, plugins, render_backend
from madpo.algos.base import make_actor
from madpo.config import upgrade_config
from madpo.envs.catalog import ScenarioError
from madpo.evaluate import Evaluation, Evaluator, load_policies, saved_policies
from madpo.run_files import CHECKPOINT_FILE, CONFIG_FILE
from madpo.train import env_spec

VIDEO_SIZE = (480, 640)  # height, width


@dataclass(frozen=True)
class RenderSettings:
    """How a video is rendered and encoded. Offscreen MuJoCo here is Mesa's software rasteriser, where a
    frame's cost is mostly filling pixels: the light's shadows (a pass over the scene into the shadow map
    and a shadowed pass over every pixel: about half of the render's time at FAST's other settings), the
    model's 4096 shadow map and 4 samples per pixel; libx264 encodes in an ffmpeg process beside it."""

    shadows: bool = False  # the light's shadows (`madpo eval --shadows`)
    shadow_size: int | None = 1024  # the shadow map's side when shadows are on; None: the model's (4096)
    multisamples: int | None = (
        0  # the offscreen buffer's samples per pixel (0: no anti-aliasing); None: the model's (4)
    )
    reflection: bool = False  # the floor's mirror image of the robot (a second pass over the scene)
    x264_preset: str | None = "veryfast"  # libx264's speed preset; None: ffmpeg's default (medium)
    single_thread_torch: bool = True  # play with cfg.torch_threads, as the trainer does, not every core


FAST = RenderSettings()
# Before the settings: shadows from the model's 4096 shadow map, 4 samples per pixel, the floor's
# reflection, x264's medium preset, torch on every core. FAST draws the same scene from the same camera
# with no shadows, edges not anti-aliased and no mirror image of the robot in the floor; SHADOWED adds the
# shadows back from a 1024 map (benchmarks/bench_video.py prints each one's frames per second and how
# their frames differ).
ORIGINAL = RenderSettings(
    shadows=True,
    shadow_size=None,
    multisamples=None,
    reflection=True,
    x264_preset=None,
    single_thread_torch=False,
)
SHADOWED = RenderSettings(shadows=True)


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
    on_frame: Callable[[int, int], None] | None = None,
    render: RenderSettings = FAST,
) -> Playback:
    """Play `episodes` (default the run's eval.episodes) deterministic episodes with the run's policies.

    With `video`, `on_frame(frames written, most frames the video can have)` is called after each frame.
    """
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
        recorder = None
        if video is not None:
            most = evaluator.quota[0] * int(cfg.env.max_episode_steps)  # copy 0's episodes, none ending early
            recorder = _VideoRecorder(evaluator.venv, video, fps, render, on_frame, most)
        threads = torch.get_num_threads()
        if render.single_thread_torch:
            torch.set_num_threads(int(cfg.torch_threads))
        try:
            evaluation = evaluator.evaluate(
                actors, max(played, 0), on_step=None if recorder is None else recorder.capture
            )
        finally:
            torch.set_num_threads(threads)
            if recorder is not None:
                recorder.close()
        return Playback(evaluation, played, source, 0 if recorder is None else recorder.frames)
    finally:
        evaluator.close()


class _VideoRecorder:
    """Copy 0 of a vector env rendered after every step into an MP4, following the robot's root body."""

    def __init__(
        self,
        venv: Any,
        path: Path,
        fps: float | None,
        render: RenderSettings = FAST,
        on_frame: Callable[[int, int], None] | None = None,
        most_frames: int = 0,
    ):
        import imageio.v2 as imageio
        import mujoco

        if (backend := render_backend.problem()) is not None:
            raise PlaybackError(backend)
        self.venv, self.frames = venv, 0
        # scene flags turned off for every frame, after update_scene has filled the scene
        self.flags_off = [
            flag
            for flag, on in (
                (mujoco.mjtRndFlag.mjRND_REFLECTION, render.reflection),
                (mujoco.mjtRndFlag.mjRND_SHADOW, render.shadows),
            )
            if not on
        ]
        self.on_frame, self.most_frames = on_frame, most_frames
        model = venv.model
        shadow_size, samples = int(model.vis.quality.shadowsize), int(model.vis.quality.offsamples)
        try:  # both are read when the renderer's context is made; neither is physics
            if render.shadow_size is not None:
                model.vis.quality.shadowsize = render.shadow_size
            if render.multisamples is not None:
                model.vis.quality.offsamples = render.multisamples
            self.renderer = mujoco.Renderer(model, *VIDEO_SIZE)
        except Exception as exc:  # noqa: BLE001 -- no OpenGL backend: one line that says what to set
            raise PlaybackError(
                f"cannot render ({type(exc).__name__}: {exc}); set MUJOCO_GL=egl or osmesa and install its "
                "library (Debian: libegl1 libegl-mesa0, or libosmesa6)"
            ) from None
        finally:
            model.vis.quality.shadowsize, model.vis.quality.offsamples = shadow_size, samples
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.camera.trackbodyid = 1 if model.nbody > 1 else 0
        # the MuJoCo robots are 1-2 m long; model.stat.extent also spans the floor plane
        self.camera.distance = min(3.5, float(model.stat.extent))
        self.camera.elevation = -20.0
        step_seconds = float(model.opt.timestep) * int(venv.frame_skip)
        rate = fps if fps is not None else 1.0 / step_seconds
        try:  # a path that cannot be written is one line here, not ffmpeg's command line later
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "wb"):
                pass
        except OSError as exc:
            self.renderer.close()
            raise PlaybackError(f"--video {path}: cannot write it ({exc.strerror or exc})") from None
        self.path = path
        extra = [] if render.x264_preset is None else ["-preset", render.x264_preset]
        self.writer = imageio.get_writer(
            path, fps=rate, codec="libx264", quality=5, macro_block_size=16, ffmpeg_params=extra
        )

    def capture(self) -> None:
        self.renderer.update_scene(self.venv.datas[0], camera=self.camera)
        for flag in self.flags_off:
            self.renderer.scene.flags[flag] = 0
        try:
            self.writer.append_data(np.asarray(self.renderer.render()))
        except OSError as exc:  # ffmpeg stopped (a full disk, a vanished directory): its first line only
            raise PlaybackError(f"--video {self.path}: ffmpeg stopped ({str(exc).splitlines()[0]})") from None
        self.frames += 1
        if self.on_frame is not None:
            self.on_frame(self.frames, self.most_frames)

    def close(self) -> None:
        self.writer.close()
        self.renderer.close()
