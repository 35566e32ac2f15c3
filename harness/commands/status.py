"""`madpo status <sweep>`: a sweep's cells from disk, from any terminal, while it runs or after."""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from harness.completion import complete_sweep_name
from harness.console import console, echo, fail, terminal_width

if TYPE_CHECKING:
    from harness.progress import SweepSnapshot


def find_sweep_dir(sweep: str, results_dir: Path) -> Path:
    """The directory of a sweep given by name (under results_dir) or by path; fails with the choices."""
    from harness import runstate
    from harness.progress import list_sweeps

    candidate = Path(sweep)
    if candidate.is_dir() and (candidate / runstate.GRID_FILE).exists():
        return candidate
    by_name = results_dir / sweep
    if by_name.is_dir():
        return by_name
    known = ", ".join(listing.name for listing in list_sweeps(results_dir)) or "none"
    fail(f"no sweep {sweep!r} under {results_dir}/ (sweeps there: {known})")


def _reconcile_with_slurm(root: Path) -> None:
    """Record Slurm tasks that ended without their runner reporting (killed for memory, cancelled, lost node),
    so the status read from disk is current."""
    from harness import runstate

    if shutil.which("squeue") is None:
        return
    cell_dirs = runstate.cell_dirs(root)
    if not runstate.slurm_tasks(cell_dirs):
        return  # nothing to ask Slurm about, so submitit is not imported either
    from harness.executors.slurm import refresh_cells  # imports submitit: only where Slurm is installed

    try:
        refresh_cells(cell_dirs)
    except Exception as exc:  # status must still print what is on disk when Slurm cannot be reached
        console.print(f"madpo: warning: could not ask Slurm about the sweep's cells: {exc}", markup=False)


def status_command(
    sweep: Annotated[
        str,
        typer.Argument(
            help="Sweep name (as in results/<name>) or its directory", autocompletion=complete_sweep_name
        ),
    ],
    results_dir: Annotated[Path, typer.Option(help="Where sweeps keep their cells")] = Path("results"),
    show_all: Annotated[
        bool, typer.Option("--all", help="List every cell, not only running and failed ones")
    ] = False,
    watch: Annotated[
        bool, typer.Option(help="Keep refreshing until no cell is running or pending (or Ctrl-C)")
    ] = False,
) -> None:
    """Cells done / running / failed / pending, running cells' steps and steps/s, and the ETA."""
    from harness.progress import live_renderable, read_snapshot, render, summary_line  # not at `--help`

    root = find_sweep_dir(sweep, results_dir)
    _reconcile_with_slurm(root)
    if not watch:
        for line in render(read_snapshot(root), show_all=show_all, width=terminal_width()):
            echo(line)
        return
    snapshot = read_snapshot(root)
    try:
        from rich.live import Live

        first = live_renderable(render(snapshot, show_all, console.width))
        with Live(first, console=console.get(), refresh_per_second=1) as live:
            while not finished(snapshot):
                time.sleep(1.0)
                snapshot = read_snapshot(root)
                live.update(live_renderable(render(snapshot, show_all, console.width)))
    except KeyboardInterrupt:
        return
    echo(f"nothing left to run: {summary_line(snapshot)}")


def finished(snapshot: SweepSnapshot) -> bool:
    """No cell is running or waiting to run: watching shows nothing new."""
    return not any(row.status in ("running", "pending") for row in snapshot.rows)
