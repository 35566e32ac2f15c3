"""Turn a PKU-MARL/DexterousHands baseline CSV (dataset/<task>/<algo>/test_rew_<n>seeds.csv) into the
reference-curve CSV `madpo report --reference LABEL=FILE.csv` draws beside the runs.

    python scripts/dexhands_reference.py DATASET.csv --scenario MuJoCo-ShadowHandDoorOpenOutward \
        --max-steps 2.5e6 --out docs/results/dexhands_learning/dexhands_happo_door_open_outward.csv

The dataset's per-seed columns are named ".../train_episode_rewards_aver_rewards/test_rew.csv": the mean
training episode reward its runner logs, so they fill `train_return` (compare with `--metric train`) and
`eval_return` is left NaN. Its runs used Isaac Gym with 2048 environments (the DexterousHands README), so
per env step they update far less often than a 128-environment run: compare scales, not sample efficiency.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import sys
from pathlib import Path

SEED_COLUMN = re.compile(r"seed(\d+)")


def convert(source: Path, scenario: str, max_steps: float) -> list[list[str]]:
    with source.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows or rows[0][:1] != ["env_step"]:
        sys.exit(f"{source}: not a DexterousHands dataset CSV (its first column must be env_step)")
    header = rows[0]
    seeds = {i: int(m.group(1)) for i, name in enumerate(header) if (m := SEED_COLUMN.search(name))}
    if not seeds:
        sys.exit(f"{source}: no per-seed columns (names containing seed<k>)")
    out = []
    for line, row in enumerate(rows[1:], start=2):
        try:
            steps = float(row[0])
        except (ValueError, IndexError):
            sys.exit(f"{source}:{line}: env_step {row[:1]} is not a number")
        if steps > max_steps:
            break
        for column, seed in seeds.items():
            value = row[column] if column < len(row) else ""
            try:
                finite = bool(value) and math.isfinite(float(value))
            except ValueError:
                sys.exit(f"{source}:{line}: {header[column]} = {value!r} is not a number")
            if finite:
                out.append([scenario, str(seed), str(int(steps)), value, "NaN"])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path)
    parser.add_argument("--scenario", required=True, help="the madpo scenario the task is ported as")
    parser.add_argument("--max-steps", type=float, default=math.inf, help="keep rows up to this env step")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    rows = convert(args.source, args.scenario, args.max_steps)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["scenario", "seed", "env_steps", "train_return", "eval_return"])
        writer.writerows(rows)
    print(f"wrote {args.out}: {len(rows)} rows")


if __name__ == "__main__":
    main()
