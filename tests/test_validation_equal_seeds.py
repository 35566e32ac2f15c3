"""scripts/validation_equal_seeds.py: madpo's and HARL's sides compared on the seeds every side has."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "validation_equal_seeds.py"
TASKS = ("HalfCheetah-6x1", "Walker2d-6x1")
SETTINGS = {"HalfCheetah-6x1": "HAPPO train.hidden=[128, 128]", "Walker2d-6x1": "HAPPO train.clip=0.1"}


def write_scores(tmp_path: Path) -> Path:
    scores = tmp_path / "table_run_scores.csv"
    with scores.open("w", newline="") as handle:
        out = csv.writer(handle)
        out.writerow(["arm", "task", "seed", "cell", "finished", "final score", "normalised"])
        for task in TASKS:
            for seed in range(1, 6):
                out.writerow(["HAPPO", task, seed, f"a{task}{seed}", True, 1000.0 + seed, 0.0])
                # seed 5 of the HARL-settings arm stopped early: it has no final score
                done = seed != 5
                out.writerow(
                    [SETTINGS[task], task, seed, f"b{task}{seed}", done, 2000.0 if done else "", 0.0]
                )
            out.writerow(["MADPO σ=1", task, 1, f"m{task}", True, 9e9, 0.0])  # not a HAPPO arm: ignored
            for seed in range(1, 7):  # seed 6 only on HARL's side
                out.writerow(["HARL HAPPO", task, seed, f"reference/{task}/{seed}", True, 3000.0, 0.0])
    return scores


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True)


def test_only_the_seeds_every_side_finished_count(tmp_path: Path) -> None:
    table = tmp_path / "equal.csv"
    out = run("--run-scores", str(write_scores(tmp_path)), "--reps", "200", "--csv", str(table))
    assert out.returncode == 0, out.stdout + out.stderr
    assert "seeds every side has on both robots: [1, 2, 3, 4]" in out.stdout
    with table.open(newline="") as handle:
        rows = {(r["side"], r["task"], r["statistic"]): r for r in csv.DictReader(handle)}
    table2 = rows[("madpo, Table 2 settings", "HalfCheetah-6x1", "mean final return")]
    assert float(table2["point"]) == 1002.5 and table2["runs"] == "4" and table2["seeds"] == "1 2 3 4"
    assert float(table2["low"]) >= 1001.0 and float(table2["high"]) <= 1004.0
    # HARL's side is the report's "HARL HAPPO" arm, its final scores the report's
    assert float(rows[("HARL", "Walker2d-6x1", "mean final return")]["point"]) == 3000.0
    assert float(rows[("madpo, HARL's settings", "Walker2d-6x1", "mean final return")]["point"]) == 2000.0
    assert rows[("HARL", "both robots", "IQM normalised")]["runs"] == "8"


def test_a_missing_input_is_one_line(tmp_path: Path) -> None:
    out = run("--run-scores", str(tmp_path / "nowhere.csv"))
    assert out.returncode != 0 and out.stdout == ""
    assert out.stderr.strip().count("\n") == 0 and "nowhere.csv is missing" in out.stderr
