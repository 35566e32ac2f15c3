"""scripts/answer_summary.py: the confirmatory study's page quotes the table the script reads off its CSVs."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGE_DIR = ROOT / "docs" / "results" / "answer"
SCRIPT = ROOT / "scripts" / "answer_summary.py"


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, check=False)


def test_the_page_quotes_the_table_of_its_own_csvs() -> None:
    done = run(str(PAGE_DIR))
    assert done.returncode == 0, done.stderr
    table = done.stdout.strip()
    assert table.startswith("| across ") and table.count("\n") == 11  # header, rule, 10 rows
    assert table in (PAGE_DIR / "README.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("damage", ["drop_paired", "drop_arm"])
def test_a_report_without_a_row_it_needs_is_one_line(tmp_path: Path, damage: str) -> None:
    for name in ("table_aggregates.csv", "table_paired.csv", "table_improvement.csv"):
        shutil.copy(PAGE_DIR / name, tmp_path / name)
    if damage == "drop_paired":
        (tmp_path / "table_paired.csv").unlink()
        expected = f"answer_summary: {tmp_path / 'table_paired.csv'}: No such file or directory"
    else:
        lines = (tmp_path / "table_aggregates.csv").read_text(encoding="utf-8").splitlines()
        kept = [line for line in lines if not line.startswith("HAPPO,")]
        (tmp_path / "table_aggregates.csv").write_text("\n".join(kept) + "\n", encoding="utf-8")
        expected = f"answer_summary: {tmp_path / 'table_aggregates.csv'}: no row with algorithm='HAPPO'"
    done = run(str(tmp_path))
    assert done.returncode == 1 and done.stderr.strip().splitlines() == [expected]


def test_drift_lists_each_seeds_gap_between_two_arms(tmp_path: Path) -> None:
    (tmp_path / "table_run_scores.csv").write_text(
        "arm,task,seed,cell,finished,final score,normalised\n"
        "MADPO,Ant-2x4,1,a,True,100.0,0.1\n"
        "MADPO incentive=none,Ant-2x4,1,b,True,90.5,0.09\n"
        "MADPO,Ant-2x4,2,c,True,50.0,0.05\n"
        "MADPO incentive=none,Ant-2x4,2,d,False,10.0,0.01\n",  # unfinished: no pair
        encoding="utf-8",
    )
    done = run(str(tmp_path), "--drift")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == (
        "Ant-2x4: |MADPO at Table 2's σ - HAPPO without entropy| in raw final return over 1 seeds: 9.5"
    )
