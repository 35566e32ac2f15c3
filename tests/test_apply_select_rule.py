"""scripts/apply_select_rule.py: sweeps/select.yaml's rule, read off a table_run_scores.csv."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "apply_select_rule.py"
FIELDS = ["arm", "task", "seed", "cell", "finished", "final score", "normalised"]


def write_table(path: Path, arms: dict[str, list[float]]) -> Path:
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(FIELDS)
        for arm, scores in arms.items():
            for k, score in enumerate(scores):
                writer.writerow([arm, f"T{k % 3}", 101 + k // 3, f"c{k}", True, 100 * score, score])
    return path


def run(table: Path, *more: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), str(table), *more], capture_output=True, text=True)


def test_the_highest_iqm_madpo_arm_is_chosen_never_a_happo_arm(tmp_path: Path) -> None:
    # "b" has the higher mean (one huge run) but the lower IQM, which trims it away; HAPPO is best
    # of all and is still not chosen
    arms = {
        "MADPO a": [0.5] * 9,
        "MADPO b": [0.4] * 8 + [9.0],
        "HAPPO": [0.9] * 9,
        "MADPO incentive=none": [0.8] * 9,
    }
    out = run(write_table(tmp_path / "t.csv", arms), "--csv", str(tmp_path / "rule.csv"))
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.strip().endswith("chosen: MADPO a")
    with (tmp_path / "rule.csv").open(newline="") as handle:
        written = {row["arm"]: row for row in csv.DictReader(handle)}
    assert written["MADPO a"]["role"] == "chosen" and written["HAPPO"]["role"] == "not a candidate"
    assert (
        float(written["MADPO b"]["iqm"]) == 0.4 and abs(float(written["MADPO b"]["mean"]) - 12.2 / 9) < 1e-5
    )
    lines = [line for line in out.stdout.splitlines() if line.startswith("| ") and "IQM" not in line]
    assert [line.split(" | ")[0][2:] for line in lines] == [
        "HAPPO",
        "MADPO incentive=none",
        "MADPO a",
        "MADPO b",
    ]


def test_a_tie_in_iqm_goes_to_the_higher_mean(tmp_path: Path) -> None:
    arms = {"MADPO low": [0.0] * 2 + [0.5] * 7, "MADPO high": [0.5] * 7 + [1.0] * 2, "HAPPO": [0.1] * 9}
    out = run(write_table(tmp_path / "t.csv", arms))
    assert out.returncode == 0 and out.stdout.strip().endswith("chosen: MADPO high"), out.stdout


def test_an_unfinished_selection_is_refused_naming_the_short_arms(tmp_path: Path) -> None:
    out = run(write_table(tmp_path / "t.csv", {"MADPO a": [0.5] * 9, "MADPO b": [0.5] * 4}))
    assert out.returncode == 1 and "MADPO b (4)" in out.stdout and "MADPO a" not in out.stdout


def test_a_run_without_a_score_or_counted_twice_is_named(tmp_path: Path) -> None:
    table = write_table(tmp_path / "t.csv", {"MADPO a": [0.5] * 9})
    with table.open("a", newline="") as handle:
        csv.writer(handle).writerow(["MADPO a", "T0", 101, "again", True, 50.0, 0.5])
        csv.writer(handle).writerow(["MADPO c", "T1", 102, "c1", True, "nan", "nan"])
    out = run(table)
    assert out.returncode == 1, out.stdout
    assert (
        "MADPO a: two runs of T0 seed 101" in out.stdout and "MADPO c: T1 seed 102 has no final" in out.stdout
    )
