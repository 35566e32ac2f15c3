"""How much MADPO's incentive changes an update, by kernel width: the probe behind
docs/checks/incentive_effect_by_sigma.md and the report's verdict thresholds.

    .venv/bin/python scripts/incentive_effect_probe.py [--out DIR] [--csv FILE] [--workers 2]

Trains MADPO on HalfCheetah-6x1 (seed 101, 40 000 env steps: 10 iterations) with the incentive monitor
measuring the effect on every iteration (algo.effect_every=1), at sigma = 1, 2, 3, 10, 30, 1000 and with
incentive_target 0.1 and 0.3 (state kernels of width 4, action kernels of width 1, sigma left at Table
2's), then prints and writes the medians over iterations 1-9 (iteration 0 has no intra-agent term) of
the effect, its KL ratio, the gradient ratio and the coefficient. Runs that already have a log are
summarised, not trained again.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from harness.runlog import read_run
from madpo import metrics as M
from madpo.sink import TOPIC_ITERATION

MADPO = Path(sys.executable).with_name("madpo")
COMMON = [
    "algo=madpo",
    "env=HalfCheetah-6x1",
    "seed=101",
    "budget=smoke",
    "budget.total_steps=40000",
    "algo.effect_every=1",
]
TARGET = ["algo.state_sigma=4.0", "algo.action_sigma=1.0"]
ARMS: dict[str, tuple[str, str, list[str]]] = {  # name -> (sigma, target, overrides)
    **{f"s{s:g}": (f"{s:g}", "", [f"algo.sigma={s}"]) for s in (1.0, 2.0, 3.0, 10.0, 30.0, 1000.0)},
    "t0.1": ("1000 (weights only)", "0.1", ["algo.incentive_target=0.1", *TARGET]),
    "t0.3": ("1000 (weights only)", "0.3", ["algo.incentive_target=0.3", *TARGET]),
}


def train(run_dir: Path, overrides: list[str]) -> None:
    if (run_dir / "run.mcap").exists():
        return
    command = [str(MADPO), "train", *COMMON, *overrides, "--run-dir", str(run_dir)]
    subprocess.run(command, check=True, capture_output=True, text=True)


def summary(run_dir: Path, sigma: str, target: str) -> dict[str, object]:
    records = read_run(run_dir / "run.mcap", topics=[TOPIC_ITERATION]).records[TOPIC_ITERATION][1:]

    def column(key: str) -> list[float]:
        return [r[key] for r in records if r.get(key) is not None]

    def median(key: str) -> str:
        return f"{statistics.median(column(key)):.3g}"

    return {
        "sigma": sigma,
        "incentive_target": target,
        "kernel widths": "state 4 / action 1" if target else "sigma",
        "iterations": len(records),
        "effect (median)": median(M.INCENTIVE_EFFECT),
        "effect (min)": f"{min(column(M.INCENTIVE_EFFECT)):.3g}",
        "effect (max)": f"{max(column(M.INCENTIVE_EFFECT)):.3g}",
        "effect KL ratio (median)": median(M.INCENTIVE_EFFECT_KL),
        "grad ratio (median)": median(M.INCENTIVE_GRAD_RATIO),
        "grad ratio max (max)": f"{max(column(M.INCENTIVE_GRAD_RATIO_MAX)):.3g}",
        "coefficient (median)": median(M.INCENTIVE_COEF),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/incentive_effect_probe"))
    parser.add_argument("--csv", type=Path, default=Path("docs/checks/incentive_effect_by_sigma.csv"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(args.workers) as pool:
        list(pool.map(lambda item: train(args.out / item[0], item[1][2]), ARMS.items()))
    rows = [summary(args.out / name, sigma, target) for name, (sigma, target, _) in ARMS.items()]
    with args.csv.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    for row in rows:
        print(", ".join(f"{k} {v}" for k, v in row.items()))
    print(f"wrote {args.csv}")


if __name__ == "__main__":
    main()
