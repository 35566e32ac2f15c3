"""`madpo eval RUN_DIR`: replay a trained run's policies deterministically, optionally into a video."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from harness.console import console, fail

PLAIN_PROGRESS_SECONDS = 10.0  # off a terminal: a progress line at most this often


def _choose_offscreen_backend() -> None:
    """MuJoCo picks its OpenGL backend once, when it is imported; on a machine without a display the one
    that works is EGL (Mesa's, from Debian's libegl1 libegl-mesa0). A MUJOCO_GL already set is kept."""
    import ctypes.util  # find_library runs ldconfig: only here, not at every start-up

    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY") and ctypes.util.find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"


def _use_recorded_plugins(run_dir: Path) -> None:
    """With MADPO_PLUGINS unset, load the plugins the run was trained with (its plugins.json), and say so.
    A variable that is set is the user's choice and is kept."""
    from harness.runstate import RunStateError, recorded_plugins
    from madpo.plugins import ENV_VAR

    if os.environ.get(ENV_VAR, "").strip() or not run_dir.is_dir():
        return
    try:
        entries = recorded_plugins(run_dir)
    except RunStateError as exc:
        fail(str(exc))
    if entries:
        os.environ[ENV_VAR] = os.pathsep.join(entries)
        console.print(
            f"plugins: {os.pathsep.join(entries)} (recorded by the run; set {ENV_VAR} to choose others)",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )


def eval_run(
    run_dir: Annotated[Path, typer.Argument(help="A run directory (madpo train's, or a sweep's cell)")],
    checkpoint: Annotated[
        int | None,
        typer.Option(
            "--checkpoint",
            help="Play the policies kept at this iteration's evaluation (default: the newest)",
        ),
    ] = None,
    episodes: Annotated[
        int | None, typer.Option(help="Episodes to play (default: the run's eval.episodes)")
    ] = None,
    video: Annotated[
        Path | None, typer.Option(help="Render copy 0's episodes into this MP4 (MuJoCo offscreen, EGL)")
    ] = None,
    shadows: Annotated[
        bool,
        typer.Option(
            "--shadows",
            help="Draw the light's shadows in the video (off by default: on software OpenGL they cost "
            "about 35-40 % of the frame rate)",
        ),
    ] = False,
) -> None:
    """Play deterministic episodes (each agent's mean action) with a run's policies; print their returns."""
    if video is not None:
        _choose_offscreen_backend()
    _use_recorded_plugins(run_dir)  # before the learning code loads its registries
    from madpo.playback import FAST, SHADOWED, PlaybackError, evaluate_run  # torch, MuJoCo: only here

    if not run_dir.is_dir():
        fail(f"{run_dir}: not a directory; give a run directory (made by madpo train or a sweep)")
    if video is not None and video.suffix.lower() != ".mp4":
        fail(f"--video {video}: give a file name ending in .mp4")
    if shadows and video is None:
        fail("--shadows: only with --video FILE.mp4 (it is how the video is drawn)")
    try:
        with _FrameProgress(video) as on_frame:
            played = evaluate_run(
                run_dir,
                iteration=checkpoint,
                episodes=episodes,
                video=video,
                on_frame=on_frame,
                render=SHADOWED if shadows else FAST,
            )
    except PlaybackError as exc:
        fail(str(exc))
    except OSError as exc:
        fail(f"{exc.filename or video}: {exc.strerror or exc}")
    evaluation = played.evaluation
    returns = evaluation.returns
    which = "last checkpoint" if played.iteration < 0 else f"iteration {played.iteration}"
    console.print(f"policies: {which} ({played.source})", highlight=False, soft_wrap=True)
    for k, (ret, length) in enumerate(zip(returns, evaluation.lengths, strict=True), 1):
        console.print(f"episode {k}: return {ret:.1f}, length {length}", highlight=False, soft_wrap=True)
    console.print(
        f"mean return {evaluation.mean_return:.1f} +- {evaluation.return_std:.1f} over "
        f"{len(returns)} episodes",
        highlight=False,
        soft_wrap=True,
    )
    if video is not None:
        console.print(f"wrote {video}: {played.frames} frames", highlight=False, soft_wrap=True)


class _FrameProgress:
    """The video's frames as they are written: a rich bar on a terminal, else a plain line at most every
    PLAIN_PROGRESS_SECONDS. The total is the most frames copy 0's episodes can have (none ending early)."""

    def __init__(self, video: Path | None) -> None:
        self.video = video
        self.progress: Any = None
        self.last_line = 0.0

    def __enter__(self) -> Any:
        if self.video is None:
            return None
        self.started = self.last_line = time.monotonic()
        rich_console = console.get()
        if rich_console.is_terminal:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self.progress = Progress(
                TextColumn(f"video {self.video}"),
                BarColumn(bar_width=16),
                MofNCompleteColumn(),
                TextColumn("frames, ETA"),
                TimeRemainingColumn(),
                console=rich_console,
                transient=True,
            )
            self.progress.__enter__()
            self.task = self.progress.add_task("video", total=None)
        return self.frame

    def __exit__(self, *exc: object) -> None:
        if self.progress is not None:
            self.progress.__exit__(*exc)

    def frame(self, frames: int, most: int) -> None:
        if self.progress is not None:
            self.progress.update(self.task, completed=frames, total=most)
            return
        now = time.monotonic()
        if now - self.last_line < PLAIN_PROGRESS_SECONDS:
            return
        self.last_line = now
        rate = frames / (now - self.started)
        console.print(
            f"video {self.video}: {frames}/{most} frames ({100 * frames / most:.0f}%), {rate:.1f} frames/s",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
