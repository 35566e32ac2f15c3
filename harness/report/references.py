"""Reference curves: another code base's returns (e.g. HARL's own HAPPO) from a CSV, drawn and scored beside
the sweeps' runs. (The reference scores that normalise returns are harness/report/normalize.py's.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from harness.report.curves import Curve
from harness.report.runs import ReportDataError, RunRecord

REFERENCE_COLUMNS = ("scenario", "seed", "env_steps", "train_return", "eval_return")
REFERENCE_SWEEP = "reference"  # the sweep name reference curves' runs carry


def reference_curves(label: str, path: Path, metric: str = "eval") -> list[Curve]:
    """Curves measured by another code base (e.g. HARL's own HAPPO, scripts/harl_reference.sh), one per
    scenario and seed of a CSV with REFERENCE_COLUMNS, drawn beside the sweeps' runs as algorithm `label`.

    Raises ReportDataError naming the file and what is wrong with it."""
    try:
        frame = pd.read_csv(path)
    except (OSError, ValueError) as exc:
        raise ReportDataError(
            f"{path}: cannot read the reference curves ({' '.join(str(exc).split())})"
        ) from None
    missing = [c for c in REFERENCE_COLUMNS if c not in frame.columns]
    if missing:
        raise ReportDataError(
            f"{path}: no column {', '.join(missing)}; expected {', '.join(REFERENCE_COLUMNS)}"
        )
    column = "eval_return" if metric == "eval" else "train_return"
    try:
        steps_all = frame["env_steps"].astype(float)
        values_all = frame[column].astype(float)
        seeds = frame["seed"].astype(int)
    except (TypeError, ValueError) as exc:
        raise ReportDataError(f"{path}: a non-numeric env_steps, seed or {column} ({exc})") from None
    curves = []
    for (scenario, seed), rows in frame.assign(seed=seeds).groupby(["scenario", "seed"], sort=True):
        steps, values = steps_all[rows.index].to_numpy(), values_all[rows.index].to_numpy()
        if not np.isfinite(steps).all():
            raise ReportDataError(f"{path}: {scenario} seed {seed} has a row without env_steps")
        logged_to = float(steps.max())
        keep = np.isfinite(values)
        if not keep.any():
            continue
        order = np.argsort(steps[keep], kind="stable")
        run = RunRecord(
            sweep=REFERENCE_SWEEP,
            cell=f"{label}_{scenario}_s{seed}",
            cell_dir=path,
            algorithm=label,
            scenario=str(scenario),
            seed=int(seed),
            overrides={},
            status="done",
            has_log=True,
            log_complete=True,
            problem=None,
            budget_steps=int(logged_to),
        )
        curves.append(Curve(run, steps[keep][order], values[keep][order], logged_to, metric))
    if not curves:
        raise ReportDataError(f"{path}: no finite {column} in any row")
    return curves
