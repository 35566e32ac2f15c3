"""The HARL validation's IQM on equal seeds: madpo's HAPPO against HARL's on the seeds both sides ran.

    .venv/bin/python scripts/validation_equal_seeds.py [--reps 2000]

madpo's side: docs/validation/madpo_final_by_seed.csv (each run's final evaluation return as
docs/validation/README.md lists it, rounded to the unit: the runs themselves are not kept in the
repository). HARL's side: the last evaluation of each seed in docs/validation/harl_reference.csv. Both are
reference-normalised as the report normalises, and the IQM over both robots gets the report's
stratified-bootstrap 95 % interval (harness.report.stats, tested equal to rliable's).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from harness.report import stats
from harness.report.normalize import reference_normalizer

DOCS = Path(__file__).resolve().parents[1] / "docs" / "validation"
TASKS = ("HalfCheetah-6x1", "Walker2d-6x1")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    madpo = pd.read_csv(DOCS / "madpo_final_by_seed.csv")
    harl = pd.read_csv(DOCS / "harl_reference.csv").dropna(subset=["eval_return"])
    harl = harl.sort_values("env_steps").groupby(["scenario", "seed"]).tail(1)
    finals = {
        "madpo": {
            t: dict(zip(g.seed, g.final_eval_return, strict=True)) for t, g in madpo.groupby("scenario")
        },
        "HARL": {t: dict(zip(g.seed, g.eval_return, strict=True)) for t, g in harl.groupby("scenario")},
    }
    seeds = sorted(set.intersection(*(set(side[t]) for side in finals.values() for t in TASKS)))
    normalize = reference_normalizer(list(TASKS))
    print(f"seeds both sides have on both robots: {seeds}")
    for name, side in finals.items():
        block = np.stack([normalize(t, np.array([side[t][s] for s in seeds], dtype=float)) for t in TASKS], 1)
        est = stats.interval_estimate(block, stats.iqm, args.reps, args.seed)
        interval = f"{float(est.point):.3f} [{float(est.low):.3f}, {float(est.high):.3f}]"
        print(f"{name}: IQM {interval} ({block.size} runs)")


if __name__ == "__main__":
    main()
