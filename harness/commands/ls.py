"""`madpo ls`: the sweeps under results/ with their cell counts."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from harness.console import console, fitted_table
from harness.progress import STATUS_ORDER, list_sweeps


def ls_command(
    results_dir: Annotated[Path, typer.Option(help="Where sweeps keep their cells")] = Path("results"),
) -> None:
    """List sweeps: cells done / running / interrupted / failed / pending, and when each last changed."""
    listings = list_sweeps(results_dir)
    if not listings:
        console.print(f"no sweeps under {results_dir}/", markup=False, highlight=False)
        return
    header = ["sweep", "cells", *STATUS_ORDER, "last change"]
    rows = []
    for listing in listings:
        changed = (
            time.strftime("%Y-%m-%d %H:%M", time.localtime(listing.updated))
            if listing.updated is not None
            else "-"
        )
        rows.append(
            [listing.name, str(listing.cells), *(str(listing.counts[s]) for s in STATUS_ORDER), changed]
        )
    table = fitted_table(header, rows, console.width, optional=["last change"], right=header[1:-1])
    console.print(table, soft_wrap=True)  # soft_wrap: a table wider than the terminal runs over, never cut
