"""scripts/compare_runs.py: two runs of one config, bit-identical or where they part."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from synthetic_sweeps import write_run

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "compare_runs.py"


def compare(a: Path, b: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPT), str(a), str(b), "--every", "2"], capture_output=True, text=True
    )


def test_identical_runs_are_called_bit_identical_and_different_ones_are_located(tmp_path: Path) -> None:
    a = write_run(tmp_path / "a", "happo", "HalfCheetah-6x1", 1, 6)
    b = write_run(tmp_path / "b", "happo", "HalfCheetah-6x1", 1, 6)  # the same data: same seed
    c = write_run(tmp_path / "c", "happo", "HalfCheetah-6x1", 2, 4)
    out = compare(a, b)
    assert out.returncode == 0, out.stderr
    assert "6 common iterations" in out.stdout and "bit-identical" in out.stdout
    out = compare(a, c)
    assert out.returncode == 0, out.stderr
    assert "4 common iterations (6 in A, 4 in B)" in out.stdout
    assert "first difference: iteration 0," in out.stdout and "bit-identical" not in out.stdout
    rows = re.findall(r"^\s*(\d+-\d+)\s", out.stdout, flags=re.MULTILINE)
    assert rows == ["0-1", "2-3"]  # windows of 2 common iterations


def test_a_missing_run_log_is_a_one_line_error(tmp_path: Path) -> None:
    a = write_run(tmp_path / "a", "happo", "HalfCheetah-6x1", 1, 3)
    out = compare(a, tmp_path / "nowhere")
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.startswith("compare_runs: ") and len(out.stderr.strip().splitlines()) == 1
