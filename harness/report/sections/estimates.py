"""What several sections compute from the curves: runs grouped by line and task, the final-score matrix of
a line, and a curve panel of bootstrapped estimates per step (whose coverage the context keeps)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd

from harness.report import figures, stats
from harness.report.context import GRID_POINTS, ReportContext
from harness.report.curves import Curve, align, step_grid

NOTE_LABEL_WIDTH = 32  # characters of a line label in a panel's note: a longer one squeezes the panels


def by_label(curves: list[Curve], label: Callable[[Curve], str]) -> dict[str, dict[str, list[Curve]]]:
    """line label -> task -> its curves, in (task, seed, cell) order."""
    out: dict[str, dict[str, list[Curve]]] = {}
    for c in sorted(curves, key=lambda c: (c.run.scenario, c.run.seed, c.run.cell)):
        out.setdefault(label(c), {}).setdefault(c.run.scenario, []).append(c)
    return out


def arm_lines(ctx: ReportContext) -> dict[str, dict[str, list[Curve]]]:
    """Every arm of the report as a line: arm label -> task -> its curves."""
    return by_label(ctx.main, lambda c: ctx.arm(c.run))


def finished_finals(ctx: ReportContext, curves: list[Curve]) -> np.ndarray:
    """The raw final scores (ctx.final) of those of `curves` whose runs finished, in their order; an arm's
    final return is their mean (the final-score table's point, and the incentive table's)."""
    scores = np.array([ctx.final(c) for c in curves], dtype=float)
    return scores[np.isfinite(scores)]


def final_matrix(
    ctx: ReportContext, by_task: dict[str, list[Curve]], tasks: list[str]
) -> tuple[np.ndarray, list[str]]:
    """[runs, tasks] normalised final scores (NaN where a task has fewer runs or a run stopped early), and
    one line per run that stopped early."""
    width = max(len(by_task.get(t, [])) for t in tasks)
    out = np.full((width, len(tasks)), np.nan)
    early = []
    for j, task in enumerate(tasks):
        for i, curve in enumerate(by_task.get(task, [])):
            score = ctx.final(curve)
            if np.isnan(score):
                early.append(
                    f"{curve.run.key} stopped at step {curve.logged_to:.0f} of {ctx.end_of(curve):.0f}"
                )
            out[i, j] = ctx.normalizer(task, np.array([score]))[0]
    return out, early


def _curve_matrix(
    ctx: ReportContext, by_task: dict[str, list[Curve]], tasks: list[str], grid: np.ndarray, normalised: bool
) -> np.ndarray:
    """[runs, tasks, grid points]: each curve on the grid inside its own range, NaN elsewhere."""
    width = max(len(by_task.get(t, [])) for t in tasks)
    out = np.full((width, len(tasks), len(grid)), np.nan)
    for j, task in enumerate(tasks):
        curves = by_task.get(task, [])
        if not curves:
            continue
        aligned = align(curves, grid)
        out[: len(curves), j] = ctx.normalizer(task, aligned) if normalised else aligned
    return out


def curve_panel(
    ctx: ReportContext,
    title: str,
    figure: str,
    lines: dict[str, dict[str, list[Curve]]],
    tasks: list[str],
    normalised: bool,
    statistic: stats.Statistic,
) -> figures.CurvePanel | None:
    """One panel of `figure`: per line, `statistic` over its runs on `tasks` at each grid step with a
    bootstrap CI; None when no line has a run there. Records the runs reaching each step in ctx.coverage."""
    curves = [c for by_task in lines.values() for t in tasks for c in by_task.get(t, [])]
    if not curves:
        return None
    grid = step_grid(curves, GRID_POINTS)
    estimates, counts, failures = {}, {}, {}
    for label, by_task in lines.items():
        present = [t for t in tasks if by_task.get(t)]
        if not present:
            continue
        failures[label] = [
            _last_point(ctx, c, normalised) for t in present for c in by_task[t] if c.run.status == "failed"
        ]
        scores = _curve_matrix(ctx, by_task, present, grid, normalised)
        estimates[label] = stats.interval_estimate(scores, statistic, ctx.reps.curve, ctx.options.seed)
        reaching = np.sum(~np.isnan(scores), axis=(0, 1))
        counts[label] = (sum(len(by_task[t]) for t in present), int(reaching[-1]))
        ctx.coverage.append(
            pd.DataFrame({"figure": figure, "panel": title, "line": label, "step": grid, "runs": reaching})
        )
    if len(set(counts.values())) == 1:
        total, last = next(iter(counts.values()))
        note = f"{total} runs per line, {last} at the last step"
    else:
        note = "\n".join(
            f"{_short(k)}: {n} runs, {m} at the last step"
            for k, (n, m) in sorted(counts.items(), key=lambda kv: figures.label_order(kv[0]))
        )
    return figures.CurvePanel(title, grid, estimates, note=note, failures=failures)


def _short(label: str, width: int = NOTE_LABEL_WIDTH) -> str:
    """A line label cut to fit a panel's note (the legend above the panels has it whole)."""
    return label if len(label) <= width else label[: width - 1] + "…"


def _last_point(ctx: ReportContext, curve: Curve, normalised: bool) -> tuple[float, float]:
    """Where a curve ends: its last step and value (normalised like the panel's lines)."""
    value = np.array([curve.values[-1]])
    return curve.last_step, float(ctx.normalizer(curve.run.scenario, value)[0] if normalised else value[0])
