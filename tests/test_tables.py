"""Tables at 80 columns: whole columns are left out before any value is cut (ids get copied into paths).

The tables are laid out by harness.console (rich's stack is too slow to import for the quick commands'
start-up goal); the last tests check that layout against rich's own Table on random tables.
"""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rich.cells import cell_len
from rich.console import Console
from rich.table import Table
from typer.testing import CliRunner

from harness.cli import app
from harness.console import Styled, cell_width, fitted_table, unstyle
from harness.progress import CellRow, SweepSnapshot, compact_count, live_renderable, render

LONG_ID = "madpo_released_MuJoCo-ShadowHandCatchUnderarm_s12_0123456789ab"  # 61 characters
MADPO_ID = "madpo_released_HalfCheetah-6x1_s1_d41f4e186b4f"  # 47 characters


def printed(lines: list[str], width: int) -> list[str]:
    """The lines as a pipe gets them (click drops the styles there); `width` is the caller's check."""
    return [unstyle(line) for line in lines]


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


def rich_layout(header: list[str], rows: list[list[str]], right: set[str], gap: int) -> list[str]:
    """What rich's Table prints for the layout fitted_table promises (box=None, pad_edge=False)."""
    table = Table(box=None, pad_edge=False, header_style="bold", padding=(0, gap, 0, 0))
    for name in header:
        table.add_column(name, justify="right" if name in right else "left", no_wrap=True)
    for row in rows:
        table.add_row(*row)
    out = io.StringIO()
    Console(file=out, width=10_000, color_system=None).print(table, soft_wrap=True)
    return out.getvalue().splitlines()


# What names and values hold: ASCII, accented letters (precomposed and combining), CJK and full-width forms.
# Rare code points (fillers, variation selectors) have widths terminals disagree on; not asserted.
LETTERS = st.one_of(
    st.characters(min_codepoint=0x21, max_codepoint=0x7E),
    st.characters(min_codepoint=0xC0, max_codepoint=0xFF),
    st.sampled_from(["\u0301", "\u0308"]),  # combining acute, diaeresis
    st.characters(min_codepoint=0x4E00, max_codepoint=0x4E80),
    st.characters(min_codepoint=0x3041, max_codepoint=0x3096),
    st.characters(min_codepoint=0xFF01, max_codepoint=0xFF5E),
)
CELL_TEXT = st.text(LETTERS, min_size=1, max_size=12)


@settings(max_examples=150, deadline=None)
@given(
    data=st.data(),
    n_cols=st.integers(1, 5),
    n_rows=st.integers(0, 4),
    narrow=st.booleans(),
)
def test_the_layout_is_riches_tables_on_random_tables(
    data: st.DataObject, n_cols: int, n_rows: int, narrow: bool
) -> None:
    header = [f"c{i}" + data.draw(CELL_TEXT) for i in range(n_cols)]
    rows = [[data.draw(CELL_TEXT) for _ in range(n_cols)] for _ in range(n_rows)]
    right = set(data.draw(st.lists(st.sampled_from(header), unique=True)))
    # narrow: a width the table cannot fit at gap 2, so the gaps narrow to 1 (no optional columns here)
    width = 1 if narrow else 10_000
    ours = [unstyle(line) for line in fitted_table(header, rows, width, right=right)]
    gap = 1 if narrow and n_cols > 1 else 2
    assert ours == rich_layout(header, rows, right, gap)


@settings(max_examples=300, deadline=None)
@given(text=st.text(st.one_of(LETTERS, st.just(" ")), max_size=20))
def test_cell_width_is_richs(text: str) -> None:
    assert cell_width(text) == cell_len(text)


def test_styles_reach_a_terminal_and_are_dropped_in_a_pipe() -> None:
    lines = fitted_table(["cell", "status"], [["a", Styled("failed", "red")]], 80)
    assert lines[1] != unstyle(lines[1]) and unstyle(lines[1]) == "a     failed"
    assert unstyle(lines[0]) == "cell  status"
    out = io.StringIO()
    Console(file=out, width=80, force_terminal=True, color_system="standard").print(live_renderable(lines))
    assert "\x1b[31m" in out.getvalue()  # the Live view keeps the colour


def test_status_in_a_pipe_prints_no_escape_codes(tmp_path: Path) -> None:
    name = "plain"
    cell = tmp_path / name / "happo_HalfCheetah-6x1_s1_0123456789ab"
    cell.mkdir(parents=True)
    (tmp_path / name / "sweep.yaml").write_text(f"name: {name}\n")
    state = '{"cell_id": "%s", "algo": "happo", "env": "HalfCheetah-6x1", "seed": 1, "status": "failed",'
    state += ' "attempts": 1, "total_steps": 1000, "error_tail": "boom"}'
    (cell / "state.json").write_text(state % cell.name)
    result = CliRunner().invoke(app, ["status", name, "--results-dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "\x1b" not in result.output
    assert any(line.split()[:2] == [cell.name, "failed"] for line in result.output.splitlines()), (
        result.output
    )
