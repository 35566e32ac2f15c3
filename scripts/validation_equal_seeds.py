"""The HARL validation on equal seeds: madpo's HAPPO against HARL's on the seeds both sides ran.

    .venv/bin/python scripts/validation_equal_seeds.py [--reps 2000] [--csv docs/validation/equal_seeds.csv]

Every side's runs come from docs/validation/table_run_scores.csv, the table `scripts/validation_docs.sh`
copies from `madpo report validation`, so a run's final return has the report's one definition (its last
evaluation). Arm "HAPPO" is the sweep's `table2` grid; "HARL HAPPO" is HARL's runs, drawn in from
harl_reference.csv by validation_docs.sh's --reference; the other HAPPO arms are the sweep's
`harl_settings` grid (their labels name the settings, which differ per robot). Per robot, the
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
HARL_ARM = "HARL HAPPO"  # the label validation_docs.sh gives HARL's curves (--reference)


def final_returns(run_scores: Path) -> dict[str, dict[str, dict[int, float]]]:
    """side -> task -> seed -> final evaluation return, of the finished runs."""
    runs = pd.read_csv(run_scores)
    runs = runs[runs["finished"].astype(bool)]
    sides: dict[str, dict[str, dict[int, float]]] = {name: {t: {} for t in TASKS} for name in SIDES}
    for row in runs.to_dict("records"):
        arm = str(row["arm"])
        if row["task"] not in TASKS or not (arm.startswith("HAPPO") or arm == HARL_ARM):
            continue
        side = SIDES[2] if arm == HARL_ARM else SIDES[0] if arm == "HAPPO" else SIDES[1]
        sides[side][row["task"]][int(row["seed"])] = float(row["final score"])
    return sides


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--run-scores", type=Path, default=DOCS / "table_run_scores.csv")
    parser.add_argument("--csv", type=Path, help="also write the rows printed here to this CSV")
    args = parser.parse_args()
    if not args.run_scores.is_file():
        sys.exit(
            f"validation_equal_seeds: {args.run_scores} is missing (scripts/validation_docs.sh writes it)"
        )
    sides = final_returns(args.run_scores)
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
