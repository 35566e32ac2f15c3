"""The released MADPO code beside madpo's `madpo_released` preset: reward per step against env steps.

Reads the peer's console logs (HARL prints "updates N/M ... total num timesteps T/..." then "Average step
reward is R." once per iteration with log_interval 1) and madpo run logs (run.mcap: each finished
episode's return over its length), and writes one tidy CSV and one figure. Used for
docs/results/released; see the README there for the commands that made the inputs.

    python scripts/released_evidence.py --peer 'released code, batch 1000'=peer_b1000.log \
        --ours 'madpo_released, batch 1000'=/tmp/ours_b1000/run.mcap --out docs/results/released
"""

from __future__ import annotations

import argparse
import csv
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from harness.runlog import read_run  # noqa: E402

STEPS_RE = re.compile(r"total num timesteps (\d+)/")
REWARD_RE = re.compile(r"Average step reward is (\S+)\.$")


def peer_rows(path: Path) -> tuple[list[tuple[int, float]], str | None]:
    """(env steps, average reward per step) per iteration, and the error line if the run died."""
    rows: list[tuple[int, float]] = []
    steps = None
    error = None
    for line in path.read_text(errors="replace").splitlines():
        if match := STEPS_RE.search(line):
            steps = int(match.group(1))
        elif (match := REWARD_RE.search(line.strip())) and steps is not None:
            rows.append((steps, float(match.group(1))))
        elif line.startswith(("ValueError", "RuntimeError")):
            error = line[:160]
    return rows, error


def ours_rows(path: Path) -> list[tuple[int, float]]:
    episodes = read_run(path, topics=["episode"]).records.get("episode", [])
    by_steps: dict[int, list[float]] = {}
    for record in episodes:
        by_steps.setdefault(int(record["env_steps"]), []).append(record["return"] / record["length"])
    return [(steps, sum(v) / len(v)) for steps, v in sorted(by_steps.items())]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--peer", action="append", default=[], help="LABEL=console log of the released code")
    parser.add_argument("--ours", action="append", default=[], help="LABEL=run.mcap of a madpo run")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    series: dict[str, list[tuple[int, float]]] = {}
    for item in args.peer:
        label, _, path = item.rpartition("=")
        series[label], error = peer_rows(Path(path))
        if error:
            print(f"{label}: ended with {error}")
    for item in args.ours:
        label, _, path = item.rpartition("=")
        series[label] = ours_rows(Path(path))
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "reward_per_step.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["run", "env_steps", "reward_per_step"])
        for label, rows in series.items():
            writer.writerows((label, steps, f"{reward:.6g}") for steps, reward in rows)
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, rows in series.items():
        ax.plot(
            [s for s, _ in rows],
            [r for _, r in rows],
            label=label,
            linestyle="--" if "code" in label else "-",
        )
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_xlabel("env steps")
    ax.set_ylabel("reward per step (symlog)")
    ax.set_title("HalfCheetah-6x1: the released MADPO code vs madpo_released")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out / "reward_per_step.png", dpi=110)
    for label, rows in series.items():
        last = rows[-1] if rows else None
        print(f"{label}: {len(rows)} points, last {last}")


if __name__ == "__main__":
    main()
