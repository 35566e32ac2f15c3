"""`madpo ls`: the sweeps under results/ with their cell counts."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from harness.console import echo, fitted_table, terminal_width


def ls_command(
    results_dir: Annotated[Path, typer.Option(help="Where sweeps keep their cells")] = Path("results"),
) -> None:
    """List sweeps: cells done / running / interrupted / failed / pending (and damaged), and when each last
    changed."""
    from harness.progress import STATUS_ORDER, list_sweeps  # here, not at every `madpo --help`

    listings = list_sweeps(results_dir)
    if not listings:
        echo(f"no sweeps under {results_dir}/")
        return
    damaged = any(listing.damaged for listing in listings)  # a column only when some cell has one
    header = ["sweep", "cells", *STATUS_ORDER, *(["damaged"] if damaged else []), "last change"]
    rows = []
    for listing in listings:
        changed = (
            time.strftime("%Y-%m-%d %H:%M", time.localtime(listing.updated))
            if listing.updated is not None
            else "-"
        )
        rows.append(
            [
                listing.name,
                str(listing.cells),
                *(str(listing.counts[s]) for s in STATUS_ORDER),
                *([str(listing.damaged)] if damaged else []),
                changed,
            ]
        )
    for line in fitted_table(header, rows, terminal_width(), optional=["last change"], right=header[1:-1]):
        echo(line)  # a table wider than the terminal runs over, never cut
