"""The run plan: each cell's directory under results/<sweep>/, what it needs (run, resume or skip), and
handing the cells that need running to an executor.

Creating a cell writes its config.yaml and state.json; an existing cell keeps everything it has.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from harness import runstate
from harness.executors import Executor
from harness.runstate import GRID_FILE, SWEEP_FILE
from harness.sweep.expand import Cell
from harness.sweep.language import SweepError, SweepSpec


@dataclass(frozen=True)
class CellPlan:
    cell: Cell
    cell_dir: Path
    status: str  # effective status before this run: pending, interrupted, running (elsewhere), done, failed
    action: str  # "run", "resume", "skip"


def sweep_dir(results_dir: Path, name: str) -> Path:
    return Path(results_dir) / name


def prepare(
    spec: SweepSpec, cells: list[Cell], results_dir: Path, rerun_failed: bool = False
) -> list[CellPlan]:
    """Create the cells' directories (config.yaml, state.json) where missing and decide what each needs.

    Existing cells keep everything they have; with `rerun_failed`, failed cells go back to pending.
    """
    root = sweep_dir(results_dir, spec.name)
    root.mkdir(parents=True, exist_ok=True)
    runstate.write_text_atomic(root / SWEEP_FILE, spec.text)
    runstate.write_json_atomic(
        root / GRID_FILE,
        {
            "sweep": spec.name,
            "budget": spec.budget,
            "source": str(spec.path),
            "cells": [c.cell_id for c in cells],
        },
    )
    return [_prepare_cell(cell, root / cell.cell_id, rerun_failed) for cell in cells]


def _prepare_cell(cell: Cell, cell_dir: Path, rerun_failed: bool) -> CellPlan:
    cell_dir.mkdir(exist_ok=True)
    # Only the lock holder writes a cell's state, so a sweep starting beside a running one cannot
    # overwrite the state of a cell the other is running.
    with runstate.holding_lock(cell_dir) as free:
        if not free:
            return CellPlan(cell, cell_dir, "running", "skip")
        if not (cell_dir / runstate.STATE_FILE).exists():
            runstate.write_text_atomic(cell_dir / runstate.CONFIG_FILE, cell.config_yaml)
            state = runstate.new_state(
                cell.cell_id, cell.sweep, cell.algo, cell.env, cell.seed, cell.overrides, cell.total_steps
            )
            if cell.grid is not None:
                state["grid"] = cell.grid
            runstate.write_state(cell_dir, state)
        try:
            state = runstate.read_state(cell_dir)
        except runstate.RunStateError as exc:
            raise SweepError(
                f"{exc}; delete that file to start the cell again (its checkpoint and log are kept)"
            ) from None
        if not (cell_dir / runstate.CONFIG_FILE).exists():
            runstate.write_text_atomic(cell_dir / runstate.CONFIG_FILE, cell.config_yaml)
        status = runstate.effective_status(state, locked=False)
        if status == "failed" and rerun_failed:
            # It goes on from its last checkpoint, like an interrupted cell (delete the cell to start over).
            runstate.update_state(cell_dir, status="pending")
        elif status in ("done", "failed"):
            return CellPlan(cell, cell_dir, status, "skip")
        action = "resume" if (cell_dir / runstate.CHECKPOINT_FILE).exists() else "run"
        return CellPlan(cell, cell_dir, status, action)


def cell_status_on_disk(cell_dir: Path) -> str:
    """A cell's effective status without creating anything ("new" when it has no directory yet)."""
    if not (cell_dir / runstate.STATE_FILE).exists():
        return "new"
    try:
        state = runstate.read_state(cell_dir)
    except runstate.RunStateError:
        return "damaged"
    return runstate.effective_status(state, runstate.is_locked(cell_dir))


def run_cells(
    plans: list[CellPlan],
    executor: Executor,
    on_tick: Callable[[], None] | None = None,
    tick_seconds: float = 1.0,
) -> dict[str, str]:
    """Submit every planned cell that needs running and wait for them; {cell_id: result}.

    Cells planned as "skip" are left alone. KeyboardInterrupt propagates after the executor has been
    shut down, which leaves every unfinished cell resumable.
    """
    to_run = [plan.cell_dir for plan in plans if plan.action != "skip"]
    try:
        jobs = executor.map_cells(to_run)
        return executor.wait(jobs, on_tick, tick_seconds)
    finally:
        executor.shutdown()
