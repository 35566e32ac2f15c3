"""Per-run final training returns of the sigma map, as docs/results/sigma_map/final_returns.csv holds them.

    .venv/bin/python scripts/sigma_map_finals.py [--results-dir results] [--out FILE.csv]

Each run's final score is the report's own (`harness.report.curves.final_score`, metric train: the mean
training return over the last 10 % of the sweep's 3e5 steps); prints the mean and per-seed values per
scenario and sigma as the Markdown table of docs/results/sigma_map/README.md.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from harness.report.curves import FINAL_WINDOW, final_score, return_curves
from harness.report.runs import load_sweeps

SIGMAS = (0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0)
SCENARIOS = ("HalfCheetah-6x1", "Walker2d-6x1", "Ant-4x2")
STEPS = 300_000  # the sweep's budget.total_steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results-dir", type=Path, default=Path("results"))
    parser.add_argument("--out", type=Path, default=Path("docs/results/sigma_map/final_returns.csv"))
    args = parser.parse_args()
    data = load_sweeps(args.results_dir, ["sigma_map"])
    finals: dict[tuple[str, object], list[tuple[int, float]]] = {}
    for curve in return_curves(data, "train").values():
        run = curve.run
        arm = run.variant_overrides.get("algo.sigma", "HAPPO") if run.algorithm == "madpo" else "HAPPO"
        finals.setdefault((run.scenario, arm), []).append((run.seed, final_score(curve, STEPS, FINAL_WINDOW)))
    print("| scenario | σ = 0.3 | 1 | 3 | 10 | 30 | 100 | 300 | 1000 | HAPPO |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for scenario in SCENARIOS:
        cells = []
        for arm in (*SIGMAS, "HAPPO"):
            runs = sorted(finals.get((scenario, arm), []))
            values = [value for _, value in runs]
            cells.append(f"{np.mean(values):.0f} ({'/'.join(f'{v:.0f}' for v in values)})" if runs else "-")
        print(f"| {scenario} | " + " | ".join(cells) + " |")
    with args.out.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["scenario", "arm", "sigma", "seed", "final_return"])
        for (scenario, arm), runs in sorted(finals.items(), key=lambda kv: (kv[0][0], str(kv[0][1]))):
            for seed, value in sorted(runs):
                sigma = "" if arm == "HAPPO" else arm
                writer.writerow(
                    [scenario, "happo" if arm == "HAPPO" else "madpo", sigma, seed, f"{value:.2f}"]
                )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
