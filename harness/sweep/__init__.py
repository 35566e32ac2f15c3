"""Sweeps: the sweep file language (language), its grid expanded into cells (expand), and the run plan
that creates each cell's directory and decides whether it runs, resumes or is skipped (plan).

The names below are the package's interface; callers import them from `harness.sweep`.
"""

from __future__ import annotations

from harness.sweep.expand import Cell, expand, hydra_value, seed_is_independent, select_cells
from harness.sweep.language import (
    DEFAULT_MAX_CELLS,
    MAX_NAME_LENGTH,
    NAME_RE,
    Grid,
    Override,
    Pattern,
    SweepError,
    SweepSpec,
    load_sweep,
)
from harness.sweep.plan import (
    CellPlan,
    adopt_upgraded_cells,
    cell_status_on_disk,
    prepare,
    run_cells,
    sweep_dir,
    upgraded_cells,
)

__all__ = [
    "DEFAULT_MAX_CELLS",
    "MAX_NAME_LENGTH",
    "NAME_RE",
    "Cell",
    "CellPlan",
    "Grid",
    "Override",
    "Pattern",
    "SweepError",
    "SweepSpec",
    "adopt_upgraded_cells",
    "cell_status_on_disk",
    "expand",
    "hydra_value",
    "load_sweep",
    "prepare",
    "run_cells",
    "seed_is_independent",
    "select_cells",
    "upgraded_cells",
    "sweep_dir",
]
