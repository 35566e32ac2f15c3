"""The confirmatory study's key numbers, read off its report's CSVs, as the Markdown table its page quotes.

    .venv/bin/python scripts/answer_summary.py [docs/results/answer]

Rows: the IQM of each arm over the report's tasks; the chosen arm's paired per-seed difference against
each HAPPO arm with its minimum detectable effect; its probability of improvement over each; the entropy
control (HAPPO without entropy - HAPPO) and the noise floor (Table 2's MADPO - HAPPO without entropy).
Every value links the CSV it comes from, so tests/test_docs.py can check the page that quotes them.
`--drift` prints instead, per task, how far Table 2's MADPO and HAPPO without entropy end apart seed by
seed (their updates differ by about 1e-7).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

CHOSEN = "MADPO action_sigma=1, incentive_target=0.03, σ=1, state_sigma=3"
HAPPO = "HAPPO"
NO_ENTROPY = "MADPO incentive=none"
TABLE2 = "MADPO"
NAMES = {
    CHOSEN: "the chosen arm",
    HAPPO: "HAPPO",
    NO_ENTROPY: "HAPPO without entropy",
    TABLE2: "MADPO at Table 2's σ",
}


class SummaryError(ValueError):
    """A report CSV is missing or lacks a row the summary needs; one line naming it."""


def rows(path: Path) -> list[dict[str, str]]:
    try:
        with path.open(encoding="utf-8", newline="") as handle:
            return list(csv.DictReader(handle))
    except OSError as exc:
        raise SummaryError(f"{path}: {exc.strerror or exc}") from None


def interval(row: dict[str, str], column: str) -> str:
    value, low, high = (float(row[f"{column}{suffix}"]) for suffix in ("", "_ci_low", "_ci_high"))
    return f"{value:.3f} [{low:.3f}, {high:.3f}]"


def find(table: list[dict[str, str]], path: Path, **match: str) -> dict[str, str]:
    for row in table:
        if all(row.get(k) == v for k, v in match.items()):
            return row
    wanted = ", ".join(f"{k}={v!r}" for k, v in match.items())
    raise SummaryError(f"{path}: no row with {wanted}")


def summary(report: Path) -> list[str]:
    """The Markdown table's lines."""
    aggregates_path, paired_path, improvement_path = (
        report / name for name in ("table_aggregates.csv", "table_paired.csv", "table_improvement.csv")
    )
    aggregates, paired, improvement = rows(aggregates_path), rows(paired_path), rows(improvement_path)
    across = [row["task"] for row in paired if row["task"].startswith("across")]
    if not across:
        raise SummaryError(f"{paired_path}: no row across tasks")
    task = across[0]
    link = {p: f"[{p.name}]({p.name})" for p in (aggregates_path, paired_path, improvement_path)}
    lines = [
        f"| {task}, normalised final return | value, 95 % CI | from |",
        "|---|---|---|",
    ]
    for arm in (CHOSEN, HAPPO, NO_ENTROPY, TABLE2):
        row = find(aggregates, aggregates_path, algorithm=arm)
        lines.append(f"| IQM, {NAMES[arm]} | **{interval(row, 'IQM')}** | {link[aggregates_path]} |")
    for a, x in ((CHOSEN, HAPPO), (CHOSEN, NO_ENTROPY), (NO_ENTROPY, HAPPO), (TABLE2, NO_ENTROPY)):
        row = find(paired, paired_path, A=a, X=x, task=task)
        mde = float(row["MDE of the paired difference"])
        lines.append(
            f"| paired per seed, {NAMES[a]} − {NAMES[x]} ({row['pairs']} pairs; detectable: "
            f"**{mde:.3f}**) | **{interval(row, 'mean paired difference')}** | {link[paired_path]} |"
        )
    for x in (HAPPO, NO_ENTROPY):
        row = find(improvement, improvement_path, A=CHOSEN, X=x)
        lines.append(
            f"| probability of improvement, {NAMES[CHOSEN]} over {NAMES[x]} | "
            f"**{interval(row, 'P(A > X)')}** | {link[improvement_path]} |"
        )
    return lines


def drift(report: Path, a: str = TABLE2, x: str = NO_ENTROPY) -> list[str]:
    """How far two arms' runs of one seed end apart in raw final return, per task: for Table 2's MADPO
    and HAPPO without entropy, whose updates differ by about 1e-7, the drift between runs of one seed."""
    path = report / "table_run_scores.csv"
    scores: dict[tuple[str, str, str], float] = {}
    for row in rows(path):
        if row["finished"] == "True":
            scores[(row["arm"], row["task"], row["seed"])] = float(row["final score"])
    lines = []
    for task in sorted({task for _, task, _ in scores}):
        seeds = sorted(
            {s for arm, t, s in scores if t == task and arm == a}
            & {s for arm, t, s in scores if t == task and arm == x},
            key=int,
        )
        gaps = [abs(scores[(a, task, s)] - scores[(x, task, s)]) for s in seeds]
        if gaps:
            shown = ", ".join(f"{gap:.1f}" for gap in sorted(gaps))
            lines.append(
                f"{task}: |{NAMES[a]} - {NAMES[x]}| in raw final return over {len(gaps)} seeds: {shown}"
            )
    if not lines:
        raise SummaryError(f"{path}: no seed with finished runs of both {a!r} and {x!r}")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("report", nargs="?", type=Path, default=Path("docs/results/answer"))
    parser.add_argument(
        "--drift",
        action="store_true",
        help="print how far Table 2's MADPO and HAPPO without entropy end apart",
    )
    args = parser.parse_args()
    try:
        print("\n".join(drift(args.report) if args.drift else summary(args.report)))
    except SummaryError as exc:
        raise SystemExit(f"answer_summary: {exc}") from None


if __name__ == "__main__":
    main()
