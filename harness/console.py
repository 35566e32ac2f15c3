"""Shared console helpers for commands: one-line errors with a non-zero exit, tables that fit."""

from __future__ import annotations

from collections.abc import Collection, Sequence
from typing import TYPE_CHECKING, NoReturn

import typer
from rich.cells import cell_len
from rich.console import Console
from rich.text import Text

if TYPE_CHECKING:
    from rich.table import Table

console = Console()
err_console = Console(stderr=True)


def fail(message: str, code: int = 2) -> NoReturn:
    """Print `madpo: error: <message>` on one line to stderr and exit with `code`."""
    err_console.print(
        f"madpo: error: {' '.join(message.split())}", markup=False, highlight=False, soft_wrap=True
    )
    raise typer.Exit(code)


def fail_unwritable(exc: OSError, where: object, option: str) -> NoReturn:
    """One line for a write refused by the OS (read-only file system, permissions, disk full)."""
    reason = exc.strerror or exc
    fail(f"{exc.filename or where}: cannot write ({reason}); {option} must be a writable directory")


def fitted_table(
    header: Sequence[str],
    rows: Sequence[Sequence[str | Text]],
    width: int,
    optional: Sequence[str] = (),
    right: Collection[str] = (),
) -> Table:
    """A plain table whose values are never cut (ids get copied into paths and commands).

    When it is wider than `width`, the `optional` columns are left out, the first one first, until it fits
    or none is left; then the gaps narrow to one space, and if that is still too wide it runs over: a
    narrow terminal loses whole columns, never parts of values.
    """
    from rich.table import Table  # only for the commands that print one (`madpo --help` does not)

    shown = list(header)
    widths = {
        name: max([cell_len(name), *(cell_len(_plain(row[i])) for row in rows)])
        for i, name in enumerate(header)
    }

    def fits(gap: int) -> bool:
        return sum(widths[c] for c in shown) + gap * (len(shown) - 1) <= width

    for name in optional:
        if fits(TABLE_GAP):
            break
        shown.remove(name)
    gap = TABLE_GAP if fits(TABLE_GAP) else 1
    table = Table(box=None, pad_edge=False, header_style="bold", padding=(0, gap, 0, 0))
    for name in shown:
        # min_width: past the last optional column the table runs over rather than cut a value
        justify = "right" if name in right else "left"
        table.add_column(name, justify=justify, no_wrap=True, min_width=widths[name])
    keep = [header.index(name) for name in shown]
    for row in rows:
        table.add_row(*(row[i] for i in keep))
    return table


TABLE_GAP = 2  # spaces between columns


def _plain(value: str | Text) -> str:
    return value.plain if isinstance(value, Text) else value
