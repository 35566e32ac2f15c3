"""scripts/compare_runs.py: two runs of one config, bit-identical or where they part."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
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
    assert re.search(r"^  iteration 0: largest relative difference \S+ \(\S+\)$", out.stdout, re.MULTILINE)
    rows = re.findall(r"^\s*(\d+-\d+)\s", out.stdout, flags=re.MULTILINE)
    assert rows == ["0-1", "2-3"]  # windows of 2 common iterations


def test_the_largest_relative_difference_leaves_out_timings_and_names_the_metric() -> None:
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        import compare_runs
    finally:
        sys.path.remove(str(SCRIPT.parent))
    a = {"iteration": 0, "loss/policy": 0.5, "kl_old": 2e-3, "wall_time": 1.0, "name": "x"}
    b = {"iteration": 0, "loss/policy": 0.5 + 1e-7, "kl_old": 2.2e-3, "wall_time": 9.0, "name": "y"}
    metric, relative = compare_runs.largest_relative_difference(a, b)
    assert metric == "kl_old" and relative == pytest.approx(0.1)
    assert compare_runs.largest_relative_difference({"grad": 0.0}, {"grad": 1.0}) == ("grad", math.inf)
    assert compare_runs.largest_relative_difference({"wall_time": 1.0}, {"wall_time": 2.0}) is None


def test_a_missing_run_log_is_a_one_line_error(tmp_path: Path) -> None:
    a = write_run(tmp_path / "a", "happo", "HalfCheetah-6x1", 1, 3)
    out = compare(a, tmp_path / "nowhere")
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.startswith("compare_runs: ") and len(out.stderr.strip().splitlines()) == 1


def test_ignored_prefixes_are_left_out_of_the_first_difference() -> None:
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        import compare_runs
    finally:
        sys.path.remove(str(SCRIPT.parent))
    a = {0: {"loss/policy": 0.5, "incentive/coef": 1.0}, 1: {"loss/policy": 0.4, "incentive/effect": 0.1}}
    b = {0: {"loss/policy": 0.5}, 1: {"loss/policy": 0.4, "incentive/effect": 0.2}}
    assert compare_runs.first_difference(a, b) == (0, "incentive/coef")
    assert compare_runs.first_difference(a, b, ("incentive/",)) is None
    b[1]["loss/policy"] = 0.3
    assert compare_runs.first_difference(a, b, ("incentive/",)) == (1, "loss/policy")
