"""The sweep's live rate and ETA come from the cells' own progress: a sweep of known rates."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from harness import runstate
from harness.progress import RateTracker, read_snapshot, summary_line

# cell -> (status, true steps/s over its time in the loop, its iterations' own steps/s, total steps)
CELLS = {
    "a": ("running", 1000.0, 3000.0, 300_000),  # evaluations take two thirds of its time
    "b": ("running", 2000.0, 5000.0, 300_000),
    "c": ("done", 4000.0, 4000.0, 100_000),
    "d": ("pending", 0.0, 0.0, 100_000),
}


def write_cells(root: Path, seconds: float, age: float = 1.0) -> None:
    """Each cell as it stands `seconds` into its run, its progress written `age` seconds ago."""
    root.mkdir(parents=True, exist_ok=True)
    runstate.write_json_atomic(root / runstate.GRID_FILE, {"sweep": root.name, "cells": list(CELLS)})
    for name, (status, rate, iteration_rate, total) in CELLS.items():
        cell = root / name
        cell.mkdir(exist_ok=True)
        state = runstate.new_state(name, root.name, "happo", "HalfCheetah-6x1", 1, {}, total)
        runstate.write_state(cell, {**state, "status": status, "attempts": int(status != "pending")})
        if status == "running":
            progress = {
                "total_steps": total,
                "time": time.time() - age,
                "env_steps": int(rate * seconds),
                "steps_per_s": iteration_rate,
                "wall_time": seconds,
            }
            (cell / runstate.PROGRESS_FILE).write_text(json.dumps(progress))


def test_the_rate_is_the_cells_steps_over_their_time_not_their_iterations_rate(tmp_path: Path) -> None:
    write_cells(tmp_path / "s", seconds=60.0)
    snapshot = read_snapshot(tmp_path / "s")
    assert snapshot.steps_per_s == pytest.approx(3000.0)  # 1000 + 2000, not 3000 + 5000
    remaining = (300_000 - 60_000) + (300_000 - 120_000) + 100_000
    assert snapshot.eta_seconds() == pytest.approx(remaining / 3000.0)
    assert "3,000 steps/s; ETA 2m53s" in summary_line(snapshot)


def test_a_cell_running_where_its_lock_cannot_be_seen_still_counts(tmp_path: Path) -> None:
    write_cells(tmp_path / "s", seconds=60.0)  # no process holds the locks: "interrupted" from here
    snapshot = read_snapshot(tmp_path / "s")
    assert snapshot.count("interrupted") == 2 and snapshot.steps_per_s == pytest.approx(3000.0)
    write_cells(tmp_path / "s", seconds=60.0, age=600.0)  # ... unless its progress is stale
    assert read_snapshot(tmp_path / "s").steps_per_s == 0.0


def test_a_resumed_cell_counts_at_most_its_iterations_rate(tmp_path: Path) -> None:
    write_cells(tmp_path / "s", seconds=60.0)
    cell = tmp_path / "s" / "a"
    progress = json.loads((cell / runstate.PROGRESS_FILE).read_text())
    progress["wall_time"] = 1.0  # resumed a second ago at 60,000 steps
    (cell / runstate.PROGRESS_FILE).write_text(json.dumps(progress))
    assert read_snapshot(tmp_path / "s").steps_per_s == pytest.approx(3000.0 + 2000.0)


def test_the_live_rate_follows_the_step_counts(tmp_path: Path) -> None:
    tracker = RateTracker(window=300.0, min_seconds=20.0)
    root = tmp_path / "s"
    for t in (0.0, 10.0):
        write_cells(root, seconds=60.0 + t)
        assert tracker.add(t, read_snapshot(root).steps_done) is None  # not long enough to tell
    for t in (30.0, 60.0, 400.0, 700.0):
        write_cells(root, seconds=60.0 + t, age=200.0)  # slow iterations: every progress looks stale
        snapshot = read_snapshot(root)
        rate = tracker.add(t, snapshot.steps_done)
        assert rate == pytest.approx(3000.0)  # the counts still grow at 1000 + 2000 steps/s
        assert f"{rate:,.0f} steps/s" in summary_line(snapshot, rate) and "ETA unknown" not in summary_line(
            snapshot, rate
        )
    assert tracker.samples[0][0] >= 400.0 - 300.0  # only the last window counts
