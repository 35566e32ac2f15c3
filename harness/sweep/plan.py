"""The run plan: each cell's directory under results/<sweep>/, what it needs (run, resume or skip), and
handing the cells that need running to an executor.

Creating a cell writes its config.yaml and state.json; an existing cell keeps everything it has. A cell
written under an older layout of the config tree is adopted under its new id (`adopt_upgraded_cells`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from omegaconf import OmegaConf

from harness import runstate
from harness.executors import Executor
from harness.runstate import GRID_FILE, SWEEP_FILE
from harness.sweep.expand import Cell
from harness.sweep.language import SweepError, SweepSpec
from madpo.config import to_yaml, upgrade_config


@dataclass(frozen=True)
class CellPlan:
    cell: Cell
    cell_dir: Path
    status: str  # effective status before this run: pending, interrupted, running (elsewhere), done, failed
    action: str  # "run", "resume", "skip"


def sweep_dir(results_dir: Path, name: str) -> Path:
    return Path(results_dir) / name


def prepare(
    spec: SweepSpec,
    cells: list[Cell],
    results_dir: Path,
    rerun_failed: bool = False,
    replace_grid: bool = False,
    rerun_only: set[str] | None = None,
) -> list[CellPlan]:
    """Create the cells' directories (config.yaml, state.json) where missing and decide what each needs.

    Existing cells keep everything they have; with `rerun_failed`, failed cells go back to pending (with
    `rerun_only`, only the cells of those ids: a slice of the grid leaves the others' errors as they are).
    A grid that leaves out cells of the one recorded for the sweep (another sweep file of the same name)
    is refused unless `replace_grid`; the done cells it leaves out stay in the grid, listed as kept.
    """
    root = sweep_dir(results_dir, spec.name)
    kept = _kept_cells(spec, cells, root, replace_grid)  # before anything is written
    root.mkdir(parents=True, exist_ok=True)
    held = adopt_upgraded_cells(cells, root)  # left under an older id: a process is running it there
    runstate.write_text_atomic(root / SWEEP_FILE, spec.text)
    grid = {
        "sweep": spec.name,
        "budget": spec.budget,
        "source": str(spec.path),
        "cells": [c.cell_id for c in cells] + kept,
    }
    if kept:
        grid[KEPT] = kept
    runstate.write_json_atomic(root / GRID_FILE, grid)
    return [
        CellPlan(cell, held[cell.cell_id], "running", "skip")
        if cell.cell_id in held
        else _prepare_cell(
            cell, root / cell.cell_id, rerun_failed and (rerun_only is None or cell.cell_id in rerun_only)
        )
        for cell in cells
    ]


KEPT = "kept"  # grid.json: done cells of an earlier grid, listed after this grid's own cells


def _recorded_grid(root: Path) -> tuple[list[str], list[str]]:
    """(the recorded grid's cell ids, those of them kept from an earlier grid); empty without a record."""
    cells = runstate.read_grid(root) or []
    try:
        kept = json.loads((root / GRID_FILE).read_text()).get(KEPT) or []
    except (OSError, ValueError, AttributeError):
        kept = []
    return cells, [str(c) for c in kept] if isinstance(kept, list) else []


def _kept_cells(spec: SweepSpec, cells: list[Cell], root: Path, replace_grid: bool) -> list[str]:
    """The recorded grid's done cells this grid leaves out, to keep listed; refuses leaving cells out
    unless `replace_grid` (SweepError, one line). Cells adopted under a newer id are not left out."""
    recorded, kept = _recorded_grid(root)
    if not recorded:
        return []
    planned = {c.cell_id for c in cells}
    adopted = {path.name for path in upgraded_cells(cells, root).values()}
    left_out = [c for c in recorded if c not in planned and c not in adopted]
    done = [c for c in left_out if cell_status_on_disk(root / c) == "done"]
    dropped = [c for c in left_out if c not in kept]
    if dropped and not replace_grid:
        done_dropped = sum(1 for c in dropped if c in done)
        raise SweepError(
            f"{spec.path}: the grid of sweep {spec.name!r} in {root} has {len(dropped)} cells this file "
            f"does not ({done_dropped} of them done; a sweep file of the same name with another grid?); "
            "give this sweep another name, or run with --replace-grid to replace the grid (its done cells "
            "stay listed)"
        )
    return done


def upgraded_cells(cells: list[Cell], root: Path) -> dict[str, Path]:
    """{planned cell id: its directory written under an older layout of the config tree}; reads only.

    A key that moves between the tree's files (madpo.config.upgrade_resolved) changes every resolved
    config's text and so every cell id, though each run is the same computation. A directory counts when
    its config.yaml, upgraded, is exactly a planned cell's config and no other directory holds that id.
    """
    planned = {cell.config_yaml: cell for cell in cells}
    current = {cell.cell_id: cell.config_yaml for cell in cells}
    found: dict[str, Path] = {}
    for cell_dir in runstate.cell_dirs(root):
        try:
            text = (cell_dir / runstate.CONFIG_FILE).read_text()
            if current.get(cell_dir.name) == text:
                continue  # a cell of today's layout under its own id: nothing to parse
            upgraded = to_yaml(upgrade_config(OmegaConf.create(text)))
        except Exception:  # noqa: BLE001 -- an unreadable config is reported by whoever runs the cell
            continue
        cell = planned.get(upgraded)
        if upgraded == text or cell is None:
            continue  # today's layout already, or not a cell of this sweep
        target = root / cell.cell_id
        if target == cell_dir or not target.exists():
            found[cell.cell_id] = cell_dir
    return found


def adopt_upgraded_cells(cells: list[Cell], root: Path) -> dict[str, Path]:
    """Give today's ids to the cell directories written under an older config layout (`upgraded_cells`),
    so a sweep resumed after a layout change goes on with its cells instead of starting them again.

    A directory whose lock a process holds is left for another time. It is renamed first and its config
    rewritten after, so a crash between the two leaves a directory that the next call finishes. Returns
    {planned id: older directory} of those left to the processes holding them.
    """
    by_id = {cell.cell_id: cell for cell in cells}
    held: dict[str, Path] = {}
    for cell_id, cell_dir in upgraded_cells(cells, root).items():
        target = root / cell_id
        with runstate.holding_lock(cell_dir) as free:
            if not free:
                held[cell_id] = cell_dir  # a process is running it (under the older code)
                continue
            if target != cell_dir:
                os.rename(cell_dir, target)
            runstate.write_text_atomic(target / runstate.CONFIG_FILE, by_id[cell_id].config_yaml)
            runstate.update_state(target, cell_id=cell_id)
    return held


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
