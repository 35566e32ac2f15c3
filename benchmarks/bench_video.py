"""`madpo eval --video` frames per second: the original render settings beside today's, in one run.

Trains a tiny HalfCheetah-6x1 run (its weights only need to move the robot), then plays one episode
into an MP4 three times at the default size (madpo.playback.VIDEO_SIZE): madpo.playback.ORIGINAL (shadows
from the model's 4096 shadow map, x264's medium preset, torch on every core), madpo.playback.FAST (the
default: no shadows) and madpo.playback.SHADOWED (`madpo eval --shadows`). Prints frames/s of each and
their ratios to the original, where each one's time goes (rendering, handing frames to ffmpeg, the rest:
policies, physics, encoding left at close), and how the rendered frames differ from the original's.

    .venv/bin/python benchmarks/bench_video.py [--steps 300] [--run-dir DIR]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from harness.commands.eval import _choose_offscreen_backend  # noqa: E402 -- before MuJoCo loads

_choose_offscreen_backend()
os.environ.setdefault("MUJOCO_GL", "egl")

from madpo import playback  # noqa: E402

SAMPLE_EVERY = 50  # frames kept for comparing the two ways


def tiny_run(run_dir: Path, steps: int) -> None:
    from madpo.config import compose_config, to_yaml
    from madpo.sink import MemorySink
    from madpo.train import train_run

    cfg = compose_config(
        [
            "algo=happo",
            "env=HalfCheetah-6x1",
            f"env.max_episode_steps={steps}",
            "train.n_envs=2",
            "train.rollout_steps=50",
            "budget.total_steps=200",
            "eval.episodes=1",
        ]
    )
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(to_yaml(cfg))
    train_run(cfg, run_dir, MemorySink())


def play(run_dir: Path, video: Path, render: playback.RenderSettings) -> dict[str, object]:
    """One episode into `video`; its time split into rendering, handing frames over, and the rest."""
    times = {"render": 0.0, "hand over": 0.0}
    samples: list[np.ndarray] = []
    original = playback._VideoRecorder.capture

    def capture(self: playback._VideoRecorder) -> None:
        t0 = time.perf_counter()
        self.renderer.update_scene(self.venv.datas[0], camera=self.camera)
        for flag in self.flags_off:
            self.renderer.scene.flags[flag] = 0
        pixels = np.asarray(self.renderer.render())
        t1 = time.perf_counter()
        self.writer.append_data(pixels)
        times["render"] += t1 - t0
        times["hand over"] += time.perf_counter() - t1
        if self.frames % SAMPLE_EVERY == 0:
            samples.append(pixels.copy())
        self.frames += 1

    playback._VideoRecorder.capture = capture
    try:
        start = time.perf_counter()
        played = playback.evaluate_run(run_dir, episodes=1, video=video, render=render)
        total = time.perf_counter() - start
    finally:
        playback._VideoRecorder.capture = original
    return {
        "frames": played.frames,
        "seconds": total,
        "fps": played.frames / total,
        "render": times["render"],
        "hand over": times["hand over"],
        "rest": total - times["render"] - times["hand over"],
        "return": played.evaluation.returns[0],
        "samples": samples,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="episode length, so frames (default 300)")
    parser.add_argument("--run-dir", type=Path, help="a run to play (default: a tiny one trained here)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = args.run_dir or Path(tmp) / "run"
        if args.run_dir is None:
            tiny_run(run_dir, args.steps)
        height, width = playback.VIDEO_SIZE
        print(f"madpo eval --video, one episode at {width}x{height}, MUJOCO_GL={os.environ['MUJOCO_GL']}")
        results = {}
        for label, render in (
            ("original", playback.ORIGINAL),
            ("today", playback.FAST),
            ("shadows", playback.SHADOWED),
        ):
            results[label] = r = play(run_dir, Path(tmp) / f"{label}.mp4", render)
            size = (Path(tmp) / f"{label}.mp4").stat().st_size
            print(
                f"  {label:8s} {r['frames']} frames in {r['seconds']:6.1f} s: {r['fps']:6.1f} frames/s "
                f"(render {1e3 * r['render'] / r['frames']:.1f} ms/frame, hand to ffmpeg "
                f"{1e3 * r['hand over'] / r['frames']:.1f}, rest {1e3 * r['rest'] / r['frames']:.1f}); "
                f"mp4 {size / 1e6:.2f} MB",
                flush=True,
            )
        old = results["original"]
        for label, what in (
            ("today", "no shadows, edges not anti-aliased, no reflection in the floor"),
            ("shadows", "shadow edges from the smaller map, edges not anti-aliased, no reflection"),
        ):
            new = results[label]
            assert old["return"] == new["return"] and old["frames"] == new["frames"], "the episodes differ"
            diffs = [
                np.abs(a.astype(int) - b.astype(int))
                for a, b in zip(old["samples"], new["samples"], strict=True)
            ]
            changed = np.mean([np.mean(d.max(axis=-1) > 0) for d in diffs])
            print(
                f"  ratio    {label}: {new['fps'] / old['fps']:.1f}x the original's frames/s; "
                f"{len(diffs)} frames sampled: {100 * changed:.1f}% of pixels differ, mean |diff| "
                f"{np.mean([d.mean() for d in diffs]):.2f} of 255 ({what})"
            )
        print(f"  (the same episode each time: return {old['return']:.2f})")


if __name__ == "__main__":
    main()
