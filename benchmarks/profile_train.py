"""Profile the training loop: where an iteration's time goes, by phase and by function.

    make profile-train                          (HAPPO on HalfCheetah-6x1, 6 iterations)
    make profile-train ALGO=hatrpo SCENARIO=Walker2d-6x1

Runs `py-spy record` (sampling, native frames off) over a few paper-setting iterations (20 envs x 200
steps, 5 PPO epochs, one core, one torch thread) and writes the collapsed stacks to
results/bench/profile-<algo>-<env>.txt. Then it prints the share of samples under each phase of an
iteration (rollout: policy, physics, buffer, observations; update: per agent, critic) and the functions
with the most own time, so the numbers behind an optimisation can be read without a flame-graph viewer
(the collapsed file opens in speedscope.app too).
"""

from __future__ import annotations

import argparse
import collections
import os
import shutil
import subprocess
import sys
from pathlib import Path

# The phases of an iteration, by the frame a stack passes through (function, file ending): a sample
# counts for the first anchor it passes (outermost first), split by the frame right below the anchor.
ANCHORS = (
    ("rollout", "collect", "madpo/train.py"),
    ("returns and advantages", "batch", "madpo/buffer.py"),
    ("update", "update", ""),
)


def run_iterations(algo: str, env: str, iterations: int) -> None:
    """The profiled body: build the run and train `iterations` iterations (the first one too)."""
    from madpo.config import compose_config
    from madpo.train import build, run_iteration

    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    cfg = compose_config([f"algo={algo}", f"env={env}", "torch_threads=1"])
    venv, learner, collector = build(cfg)
    try:
        collector.set_current(*venv.reset())
        for iteration in range(iterations):
            run_iteration(cfg, learner, collector, iteration)
    finally:
        venv.close()


def frames_of(stack: str) -> list[tuple[str, str]]:
    """[(function, file)] outermost first, from one py-spy collapsed stack ("fn (file:line);...")."""
    frames = []
    for frame in stack.split(";"):
        name, _, where = frame.partition(" (")
        frames.append((name.strip(), where.rsplit(":", 1)[0]))
    return frames


def phase_of(frames: list[tuple[str, str]]) -> tuple[str, str]:
    """(phase, what under it): the anchor's phase and the function called from it ("own": the anchor's
    own lines)."""
    for i, (function, where) in enumerate(frames):
        for phase, name, file in ANCHORS:
            named = function == name or function.endswith(f".{name}")
            if named and where.endswith(file) and (file or "madpo/algos/" in where):
                below = f"{frames[i + 1][0]} ({_short(frames[i + 1][1])})" if i + 1 < len(frames) else "own"
                return phase, below
    return "other", ""


REPO = str(Path(__file__).resolve().parents[1]) + "/"


def _short(where: str) -> str:
    """A frame's file relative to the repository or to site-packages."""
    return where.split("site-packages/")[-1].removeprefix(REPO)


def summarise(collapsed: Path, top: int) -> str:
    phases: collections.Counter[str] = collections.Counter()
    parts: collections.Counter[tuple[str, str]] = collections.Counter()
    own: collections.Counter[str] = collections.Counter()
    total = setup = 0
    for line in collapsed.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        if not stack:
            continue
        n = int(count)
        frames = frames_of(stack)
        if not any(f == "run_iteration" for f, _ in frames):
            setup += n  # imports, building the envs and networks: not part of an iteration
            continue
        total += n
        phase, below = phase_of(frames)
        phases[phase] += n
        parts[phase, below] += n
        function, where = frames[-1]
        own[f"{function} ({_short(where)})"] += n
    if total == 0:
        return "no samples"
    lines = [
        f"{total} samples in the iterations ({setup} more in set-up, left out); their share by phase, and by "
        "the call under it:"
    ]
    for phase, n in phases.most_common():
        lines.append(f"  {n / total:6.1%}  {phase}")
        lines += [
            f"      {m / total:6.1%}  {below}"
            for (p, below), m in parts.most_common()
            if p == phase and below and m / total >= 0.005
        ]
    lines.append(f"most own time (top {top}):")
    lines += [f"  {n / total:6.1%}  {name}" for name, n in own.most_common(top)]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", default="happo")
    parser.add_argument("--env", default="HalfCheetah-6x1")
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--rate", type=int, default=200, help="py-spy samples per second")
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--body", action="store_true", help=argparse.SUPPRESS)  # the profiled child
    args = parser.parse_args()
    if args.iterations < 1:
        parser.error(f"--iterations must be >= 1, got {args.iterations}")
    if args.body:
        run_iterations(args.algo, args.env, args.iterations)
        return
    spy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    if not Path(spy).exists():
        sys.exit("profile-train: py-spy is not installed (pip install -e '.[dev]')")
    out = Path("results/bench") / f"profile-{args.algo}-{args.env}.txt"
    out.parent.mkdir(parents=True, exist_ok=True)
    command = [
        spy, "record", "--format", "raw", "--rate", str(args.rate), "--output", str(out), "--",
        sys.executable, __file__, "--body", "--algo", args.algo, "--env", args.env,
        "--iterations", str(args.iterations),
    ]  # fmt: skip
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    print(f"profile-train: {args.algo} on {args.env}, {args.iterations} iterations; collapsed stacks: {out}")
    print(summarise(out, args.top))


if __name__ == "__main__":
    main()
