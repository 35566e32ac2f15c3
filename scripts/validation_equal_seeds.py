"""The HARL validation on equal seeds: madpo's HAPPO against HARL's on the seeds both sides ran.

    .venv/bin/python scripts/validation_equal_seeds.py [--reps 2000] [--csv docs/validation/equal_seeds.csv]

madpo's side: every run's final evaluation return in docs/validation/table_run_scores.csv, the table
`scripts/validation_docs.sh` copies from `madpo report validation`. Arm "HAPPO" is the sweep's `table2`
grid; the other HAPPO arms are its `harl_settings` grid (their labels name the settings, which differ per
robot). HARL's side: the last evaluation of each seed in docs/validation/harl_reference.csv. Per robot, the
mean final return with a 95 % bootstrap CI over seeds; over both robots, the IQM of the reference-normalised
scores (as the report normalises) with the report's stratified-bootstrap 95 % CI (harness.report.stats,
tested equal to rliable's). The two code bases share no random draws, so seeds are matched by number only
(the same count on each side), never paired.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from harness.report import stats
from harness.report.normalize import reference_normalizer

DOCS = Path(__file__).resolve().parents[1] / "docs" / "validation"
TASKS = ("HalfCheetah-6x1", "Walker2d-6x1")
SIDES = ("madpo, Table 2 settings", "madpo, HARL's settings", "HARL")


def final_returns(run_scores: Path, harl_reference: Path) -> dict[str, dict[str, dict[int, float]]]:
    """side -> task -> seed -> final evaluation return."""
    madpo = pd.read_csv(run_scores)
    madpo = madpo[madpo["finished"].astype(bool)]
    harl = pd.read_csv(harl_reference).dropna(subset=["eval_return"])
    harl = harl.sort_values("env_steps").groupby(["scenario", "seed"]).tail(1)
    sides: dict[str, dict[str, dict[int, float]]] = {name: {t: {} for t in TASKS} for name in SIDES}
    for row in madpo.to_dict("records"):
        if row["task"] in TASKS and str(row["arm"]).startswith("HAPPO"):
            side = SIDES[0] if row["arm"] == "HAPPO" else SIDES[1]
            sides[side][row["task"]][int(row["seed"])] = float(row["final score"])
    for row in harl.itertuples(index=False):
        if row.scenario in TASKS:
            sides[SIDES[2]][row.scenario][int(row.seed)] = float(row.eval_return)
    return sides


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--run-scores", type=Path, default=DOCS / "table_run_scores.csv")
    parser.add_argument("--harl", type=Path, default=DOCS / "harl_reference.csv")
    parser.add_argument("--csv", type=Path, help="also write the rows printed here to this CSV")
    args = parser.parse_args()
    for path in (args.run_scores, args.harl):
        if not path.is_file():
            sys.exit(f"validation_equal_seeds: {path} is missing (scripts/validation_docs.sh writes it)")
    sides = final_returns(args.run_scores, args.harl)
    seeds = sorted(set.intersection(*(set(side[t]) for side in sides.values() for t in TASKS)))
    if len(seeds) < 2:
        sys.exit(f"validation_equal_seeds: the three sides share {len(seeds)} seed(s) on both robots; need 2")
    print(f"seeds every side has on both robots: {seeds}")
    normalize = reference_normalizer(list(TASKS))
    rows = []
    for name, side in sides.items():
        raw = {t: np.array([side[t][s] for s in seeds], dtype=float) for t in TASKS}
        for t in TASKS:
            est = stats.interval_estimate(raw[t][:, None], stats.mean, args.reps, args.seed)
            rows.append((name, t, "mean final return", len(seeds), est))
        block = np.stack([normalize(t, raw[t]) for t in TASKS], 1)
        rows.append(
            (
                name,
                "both robots",
                "IQM normalised",
                block.size,
                stats.interval_estimate(block, stats.iqm, args.reps, args.seed),
            )
        )
    for name, task, statistic, n, est in rows:
        digits = 3 if statistic.startswith("IQM") else 0
        print(
            f"{name:24} {task:16} {statistic:18} n={n:2}  {float(est.point):.{digits}f} "
            f"[{float(est.low):.{digits}f}, {float(est.high):.{digits}f}]"
        )
    if args.csv:
        with args.csv.open("w", newline="") as f:
            out = csv.writer(f)
            out.writerow(["side", "task", "statistic", "runs", "point", "low", "high", "seeds"])
            for name, task, statistic, n, est in rows:
                out.writerow(
                    [
                        name,
                        task,
                        statistic,
                        n,
                        *(round(float(v), 4) for v in (est.point, est.low, est.high)),
                        " ".join(map(str, seeds)),
                    ]
                )
        print(f"wrote {args.csv}")


if __name__ == "__main__":
    main()
