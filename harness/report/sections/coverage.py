"""The coverage section: how many runs each cell (algorithm x task x overrides) has and how far they got,
with a warning for cells with fewer than MIN_RUNS runs, and coverage_curves.csv, the runs reaching each
step of every curve panel drawn before it."""

from __future__ import annotations

import numpy as np
import pandas as pd

from harness.report import figures, tables
from harness.report.context import ReportContext
from harness.report.labels import label_of
from harness.report.runs import RunRecord

MIN_RUNS = 5  # rliable's advice and the paper's seed count: fewer runs per cell gets a warning


def coverage(ctx: ReportContext) -> None:
    rows = []
    # a cell is an arm on a task, named as every figure and table names it ('MADPO σ=30')
    cells: dict[tuple[str, str, str], list[RunRecord]] = {}
    for r in ctx.data.runs:
        cells.setdefault((label_of(r.algorithm), r.scenario, ctx.variant(r)), []).append(r)
    for (label, scenario, overrides), members in sorted(cells.items(), key=_cell_order):
        with_curve = [ctx.curves[r.key] for r in members if r.key in ctx.curves]
        finished = [c for c in with_curve if np.isfinite(ctx.final(c))]
        rows.append(
            {
                "algorithm": label,
                "task": scenario,
                "overrides": overrides or "-",
                "runs": len(members),
                "with returns": len(with_curve),
                "finished": len(finished),
                "logs recovered": sum(1 for r in members if r.problem),
                "last step (min-max)": (
                    f"{min(c.logged_to for c in with_curve):.0f}-{max(c.logged_to for c in with_curve):.0f}"
                )
                if with_curve
                else "-",
            }
        )
        # counted by runs with returns: a sweep's pending cells are runs in name only
        arm = f"{label}{' ' + overrides if overrides else ''} on {scenario}"
        of = f" (of {len(members)} in the sweep)" if len(with_curve) < len(members) else ""
        if not with_curve:
            ctx.warn(f"{arm}: no run has returns yet{of}; it is in no figure or table of scores")
        elif len(with_curve) < MIN_RUNS:
            ctx.warn(
                f"{arm}: {len(with_curve)} runs with returns{of}, fewer than {MIN_RUNS}; its confidence "
                "intervals are unreliable"
            )
    for r in ctx.data.runs:
        name = f"{r.key} ({label_of(r.algorithm)}, {r.scenario}, seed {r.seed})"
        if r.gaps:
            ctx.warn(
                f"{name}: its log has {r.gaps}; its curves join the iterations on either side of the gap"
            )
        curve = ctx.curves.get(r.key)
        if curve is not None and curve.not_finite_at is not None:
            ctx.warn(
                f"{name}: its last evaluation (step {curve.not_finite_at:.0f}) has no finite return; a run's "
                "final score is its last evaluation, so this run has none and is left out of the final "
                "scores (its curve ends at its last finite evaluation)"
            )
    ctx.save_table(
        tables.Table(
            "table_runs",
            "Runs per cell",
            "Every run found, by algorithm, task and the overrides that set its arm apart (as the arm labels "
            "name them; settings every run shares are none): runs with logged returns, runs that reached "
            "the final step, logs recovered from damage or truncation, and the range of last steps.",
            pd.DataFrame(rows),
        )
    )
    if ctx.coverage:
        pd.concat(ctx.coverage, ignore_index=True).to_csv(ctx.out / "coverage_curves.csv", index=False)
        ctx.save_file(
            "coverage_curves.csv", "runs reaching each step of each line of the curve figures (CSV)"
        )


def _cell_order(item: tuple[tuple[str, str, str], list[RunRecord]]) -> tuple:
    """Cells by algorithm, task, then their arms in the report's label order (σ=3 before σ=10)."""
    (label, scenario, overrides), _ = item
    return (label, scenario, figures.label_order(f"{label} {overrides}".strip()))
