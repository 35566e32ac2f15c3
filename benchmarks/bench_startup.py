"""Start-up of the quick commands (goal: each within 0.3 s on these 2-core machines), beside `python -c pass`.

Every command runs as a user runs it (the installed `madpo` script, a fresh interpreter), `--repeats` times
interleaved with the others so load changes hit them alike; the median wall time is printed with its ratio to
a bare interpreter's. `status` and `ls` read a small synthetic results directory; `envs` reads the shipped
dims table. Run on an otherwise idle machine: a sweep running beside it slows every number alike.

    python benchmarks/bench_startup.py [--repeats 15]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GOAL_SECONDS = 0.3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    madpo = shutil.which("madpo") or str(Path(sys.executable).with_name("madpo"))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        make_results(root / "results")
        commands = {
            "python -c pass": [sys.executable, "-c", "pass"],
            "madpo --help": [madpo, "--help"],
            "madpo --version": [madpo, "--version"],
            "madpo status demo": [madpo, "status", "demo"],
            "madpo ls": [madpo, "ls"],
            "madpo envs": [madpo, "envs"],
        }
        times: dict[str, list[float]] = {name: [] for name in commands}
        for _ in range(args.repeats):
            for name, argv in commands.items():
                start = time.perf_counter()
                proc = subprocess.run(argv, cwd=root, capture_output=True, text=True)
                times[name].append(time.perf_counter() - start)
                if proc.returncode != 0:
                    sys.exit(f"{name} exited {proc.returncode}: {proc.stderr.strip()}")
    base = statistics.median(times["python -c pass"])
    print(f"start-up, median of {args.repeats} runs (goal: each madpo command within {GOAL_SECONDS} s)")
    print(f"{'command':<20}{'median s':>10}{'min s':>8}{'x pass':>8}  goal")
    for name, values in times.items():
        median = statistics.median(values)
        goal = "" if name.startswith("python") else ("met" if median <= GOAL_SECONDS else "NOT met")
        print(f"{name:<20}{median:>10.3f}{min(values):>8.3f}{median / base:>8.1f}  {goal}")


def make_results(results: Path) -> None:
    """One sweep of 20 cells, half done: what `status` and `ls` read on a real results directory."""
    sweep = results / "demo"
    sweep.mkdir(parents=True)
    (sweep / "sweep.yaml").write_text("name: demo\n")
    for seed in range(1, 21):
        cell = sweep / f"happo_HalfCheetah-6x1_s{seed}_{seed:012x}"
        cell.mkdir()
        done = seed <= 10
        state = {
            "cell_id": cell.name,
            "algo": "happo",
            "env": "HalfCheetah-6x1",
            "seed": seed,
            "status": "done" if done else "pending",
            "attempts": int(done),
            "total_steps": 1_000_000,
            "summary": {"env_steps": 1_000_000} if done else None,
        }
        (cell / "state.json").write_text(json.dumps(state))


if __name__ == "__main__":
    main()
