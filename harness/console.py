"""Shared console helpers for commands: one-line errors with a non-zero exit, tables that fit.

The quick commands (`status`, `ls`, `envs`, errors) print through click, which Typer has loaded already:
rich's console and table stack costs about 0.1 s to import and render, a third of their 0.3 s start-up
goal. rich stays for what it does that click does not (live views, progress bars) and loads on first use.
"""

from __future__ import annotations

import re
import shutil
import unicodedata
from collections.abc import Collection, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple, NoReturn

import typer

if TYPE_CHECKING:
    from rich.console import Console


class _LazyConsole:
    """A rich Console made on first attribute access; `console.print(...)` reads as with a Console."""

    def __init__(self, **options: Any) -> None:
        self._options = options
        self._console: Console | None = None

    def get(self) -> Console:
        if self._console is None:
            from rich.console import Console

            self._console = Console(**self._options)
        return self._console

    def __getattr__(self, name: str) -> Any:
        return getattr(self.get(), name)


# Handed to rich itself (Live, Progress) as `console.get()`, the Console, not this stand-in.
console = _LazyConsole()
err_console = _LazyConsole(stderr=True)


def fail(message: str, code: int = 2) -> NoReturn:
    """Print `madpo: error: <message>` on one line to stderr and exit with `code`."""
    typer.echo(f"madpo: error: {' '.join(message.split())}", err=True)
    raise typer.Exit(code)


def fail_unwritable(exc: OSError, where: object, option: str) -> NoReturn:
    """One line for a write refused by the OS (read-only file system, permissions, disk full)."""
    reason = exc.strerror or exc
    fail(f"{exc.filename or where}: cannot write ({reason}); {option} must be a writable directory")


class Styled(NamedTuple):
    """A table cell with a style: a click colour ("green", "red", ...), "bold" or "dim"."""

    text: str
    style: str


def styled(text: str, style: str) -> str:
    """`text` with the ANSI codes of `style`; click drops them where stdout is not a terminal."""
    if style in ("bold", "dim", "italic"):
        return typer.style(text, **{style: True})
    return typer.style(text, fg=style)


def unstyle(text: str) -> str:
    """`text` without its ANSI style codes: what a pipe receives from `echo`."""
    return _ANSI_STYLE.sub("", text)


_ANSI_STYLE = re.compile(r"\x1b\[[0-9;]*m")


def echo(line: str = "") -> None:
    """Print one line to stdout (ANSI styles only on a terminal)."""
    typer.echo(line)


def terminal_width() -> int:
    """Columns of the terminal, $COLUMNS when set, else 80 (pipes, CI logs): what rich's Console uses."""
    return shutil.get_terminal_size((80, 24)).columns


def cell_width(text: str) -> int:
    """Terminal columns `text` takes: East Asian wide characters two, marks and format characters none."""
    if text.isascii():
        return len(text)
    return sum(_char_width(c) for c in text)


def _char_width(char: str) -> int:
    if unicodedata.category(char) in ("Mn", "Me", "Cf"):
        return 0
    return 2 if unicodedata.east_asian_width(char) in "WF" else 1


def fitted_table(
    header: Sequence[str],
    rows: Sequence[Sequence[str | Styled]],
    width: int,
    optional: Sequence[str] = (),
    right: Collection[str] = (),
) -> list[str]:
    """A plain table whose values are never cut (ids get copied into paths and commands), as lines.

    When it is wider than `width`, the `optional` columns are left out, the first one first, until it fits
    or none is left; then the gaps narrow to one space, and if that is still too wide it runs over: a
    narrow terminal loses whole columns, never parts of values. The header is bold, `right` columns are
    right-aligned; the layout is rich's `Table(box=None, pad_edge=False)` (tests/test_tables.py compares).
    """
    shown = list(header)
    widths = {
        name: max([cell_width(name), *(cell_width(_plain(row[i])) for row in rows)])
        for i, name in enumerate(header)
    }

    def fits(gap: int) -> bool:
        return sum(widths[c] for c in shown) + gap * (len(shown) - 1) <= width

    for name in optional:
        if fits(TABLE_GAP):
            break
        shown.remove(name)
    gap = " " * (TABLE_GAP if fits(TABLE_GAP) else 1)
    keep = [header.index(name) for name in shown]

    def line(cells: Sequence[str | Styled], style: str | None = None) -> str:
        out = []
        for name, cell in zip(shown, cells, strict=True):
            text = _plain(cell)
            pad = " " * (widths[name] - cell_width(text))
            cell_style = style or (cell.style if isinstance(cell, Styled) else None)
            text = styled(text, cell_style) if cell_style else text
            out.append(pad + text if name in right else text + pad)
        return gap.join(out)

    return [line(shown, "bold"), *(line([row[i] for i in keep]) for row in rows)]


TABLE_GAP = 2  # spaces between columns


def _plain(value: str | Styled) -> str:
    return value if isinstance(value, str) else value.text
