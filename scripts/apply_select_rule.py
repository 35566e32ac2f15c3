"""Apply sweeps/select.yaml's pre-registered rule to the selection report's table_run_scores.csv.

The rule (written in the sweep file before any cell ran): the chosen arm is the MADPO arm with the highest
IQM over its 9 runs (3 scenarios x 3 seeds) of the reference-normalised final evaluation return; ties go
to the arm with the higher mean. The HAPPO arms (HAPPO, and MADPO with incentive=none) are ranked beside
them for reading, never chosen. The IQM is rliable's (`metrics.aggregate_iqm`: scipy's 25 % trimmed mean),
the one the report's aggregates table uses.

    .venv/bin/python scripts/apply_select_rule.py docs/results/select/table_run_scores.csv \
        --csv docs/results/select/selection_rule.csv

Exits 1, naming the arms, when an arm has fewer runs than the rule needs (a selection not yet finished).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np
from rliable import metrics

RUNS_PER_ARM = 9  # 3 scenarios x 3 seeds
NOT_CANDIDATES = ("HAPPO", "MADPO incentive=none")  # the two HAPPO arms: read beside, never chosen


def arm_scores(table: Path) -> tuple[dict[str, list[float]], list[str]]:
    """Each arm's normalised final scores of finished runs, and what keeps the rule from applying: a
    finished run without a final score, or two runs of one arm on one task and seed."""
    scores: dict[str, list[float]] = {}
    seen: set[tuple[str, str, str]] = set()
    problems: list[str] = []
    with table.open(newline="") as handle:
        for row in csv.DictReader(handle):
            if row["finished"] != "True":
                continue
            key = (row["arm"], row["task"], row["seed"])
            if key in seen:
                problems.append(f"{row['arm']}: two runs of {row['task']} seed {row['seed']}")
            seen.add(key)
            if row["normalised"] in ("", "nan"):
                problems.append(f"{row['arm']}: {row['task']} seed {row['seed']} has no final score")
                continue
            scores.setdefault(row["arm"], []).append(float(row["normalised"]))
    return scores, problems


def rank(scores: dict[str, list[float]]) -> list[tuple[str, float, float, int]]:
    """(arm, IQM, mean, runs), best first by IQM then mean."""
    rows = [
        (arm, float(metrics.aggregate_iqm(np.asarray(s))), float(np.mean(s)), len(s))
        for arm, s in scores.items()
    ]
    return sorted(rows, key=lambda row: (-row[1], -row[2]))


def choose(ranked: list[tuple[str, float, float, int]]) -> str:
    """The rule's arm: the first MADPO candidate of the ranking."""
    return next(arm for arm, *_ in ranked if arm not in NOT_CANDIDATES)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("table", type=Path, help="the selection report's table_run_scores.csv")
    parser.add_argument("--csv", type=Path, help="also write the ranking here (arm, runs, iqm, mean, role)")
    args = parser.parse_args(argv)
    scores, problems = arm_scores(args.table)
    if problems:
        print(f"{args.table}: the rule cannot apply: {'; '.join(problems)}")
        return 1
    short = {arm: len(s) for arm, s in scores.items() if len(s) != RUNS_PER_ARM}
    if short or not scores:
        listed = ", ".join(f"{arm} ({n})" for arm, n in short.items()) or "none"
        print(f"{args.table}: the rule needs {RUNS_PER_ARM} finished runs of every arm; not so: {listed}")
        return 1
    ranked = rank(scores)
    print("| arm | runs | IQM | mean | |")
    print("|---|---|---|---|---|")
    chosen = choose(ranked)
    roles = {
        arm: "chosen" if arm == chosen else "not a candidate" if arm in NOT_CANDIDATES else "candidate"
        for arm, *_ in ranked
    }
    for arm, iqm, mean, runs in ranked:
        mark = "" if roles[arm] == "candidate" else roles[arm]
        print(f"| {arm} | {runs} | {iqm:.4f} | {mean:.4f} | {mark} |")
    print(f"\nchosen: {chosen}")
    if args.csv is not None:
        with args.csv.open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["arm", "runs", "iqm", "mean", "role"])
            for arm, iqm, mean, runs in ranked:
                writer.writerow([arm, runs, f"{iqm:.6g}", f"{mean:.6g}", roles[arm]])
    return 0


if __name__ == "__main__":
    sys.exit(main())
