"""Tables at 80 columns: whole columns are left out before any value is cut (ids get copied into paths)."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from rich.console import Console
from typer.testing import CliRunner

from harness.cli import app
from harness.console import fitted_table
from harness.progress import CellRow, SweepSnapshot, compact_count, render

LONG_ID = "madpo_released_MuJoCo-ShadowHandCatchUnderarm_s12_0123456789ab"  # 61 characters
MADPO_ID = "madpo_released_HalfCheetah-6x1_s1_d41f4e186b4f"  # 47 characters


def printed(renderable: object, width: int) -> list[str]:
    out = io.StringIO()
    Console(file=out, width=width, color_system=None).print(renderable)
    return out.getvalue().splitlines()


def row(cell_id: str, status: str, steps: int, total: int, rate: float | None) -> CellRow:
    return CellRow(cell_id, "madpo", "HalfCheetah-6x1", 1, status, 2, steps, total, rate, 1.0, None)


@pytest.mark.parametrize(
    ("n", "text"),
    [(0, "0"), (4_000, "4,000"), (9_999, "9,999"), (10_000, "10k"), (848_000, "848k"), (999_499, "999k")]
    + [(999_500, "1M"), (1_000_000, "1M"), (2_500_000, "2.5M"), (10_000_000, "10M"), (123_456_789, "123M")]
    + [(999_499_999, "999M"), (1_234_567_890, "1.23G")],
)
def test_step_counts_are_compact(n: int, text: str) -> None:
    assert compact_count(n) == text


@pytest.mark.parametrize("width", [80, 100, 200])
def test_status_table_fits_the_width_and_never_cuts_a_cell_id(width: int) -> None:
    snapshot = SweepSnapshot(
        "s",
        [
            row(MADPO_ID, "interrupted", 848_000, 1_000_000, None),
            row("happo_HalfCheetah-6x1_s1_b91de6b966e5", "running", 48_000, 1_000_000, 1158.4),
        ],
    )
    lines = printed(render(snapshot, width=width), width)
    table = lines[1:]
    assert all(len(line) <= width for line in table), table
    assert any(line.split()[:3] == [MADPO_ID, "interrupted", "848k/1M"] for line in table)
    assert any(
        line.split()[:3] == ["happo_HalfCheetah-6x1_s1_b91de6b966e5", "running", "48k/1M"] for line in table
    )
    header = table[0].split()
    # the least useful columns go first; at 200 columns nothing is left out
    assert header[:3] == ["cell", "status", "steps"]
    if width == 200:
        assert header == ["cell", "status", "steps", "%", "steps/s", "tries"]
        assert table[1].split()[3:] == ["5%", "1,158", "2"]  # running cells first


def test_a_table_too_wide_even_without_its_optional_columns_runs_over_instead_of_cutting() -> None:
    table = fitted_table(["id", "a", "b"], [[LONG_ID, "x", "y"]], width=40, optional=["b"])
    lines = printed(table, 200)
    assert lines[0].split() == ["id", "a"] and lines[1].split() == [LONG_ID, "x"]


def test_optional_columns_are_dropped_only_as_far_as_needed() -> None:
    rows = [["a" * 30, "b" * 10, "c" * 10, "d" * 10]]
    header = ["w", "x", "y", "z"]
    # 30 + 10 + 10 + 10 plus three gaps of 2 is 66: at 60 only z goes, at 50 z and y, at 70 none
    for width, shown in [(70, "wxyz"), (60, "wxy"), (50, "wx")]:
        lines = printed(fitted_table(header, rows, width, optional=["z", "y"]), 200)
        assert "".join(lines[0].split()) == shown, width


def test_a_narrow_terminal_gets_whole_values_from_the_commands(tmp_path: Path) -> None:
    name = "a_sweep_with_a_name_longer_than_the_terminal"
    (tmp_path / name).mkdir()
    (tmp_path / name / "sweep.yaml").write_text(f"name: {name}\n")
    result = CliRunner().invoke(app, ["ls", "--results-dir", str(tmp_path)], env={"COLUMNS": "30"})
    assert result.exit_code == 0, result.output
    assert any(line.startswith(f"{name} ") for line in result.output.splitlines()), result.output
