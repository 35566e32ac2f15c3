"""Shared console helpers for commands: one-line errors with a non-zero exit."""

from __future__ import annotations

from typing import NoReturn

import typer
from rich.console import Console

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
