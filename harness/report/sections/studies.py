"""The studies section: for each study of harness/report/studies.py that the data holds (MADPO runs that
override the studied setting, with at least two values once runs at the default count as the default), the
final IQM per value beside HAPPO's, the IQM curves per value, and a table.

A study uses the MADPO runs that override nothing but its key, on the tasks where every value has runs.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from harness.report import figures, stats, tables
from harness.report.context import BASELINE, FINAL_WINDOW, ReportContext
from harness.report.curves import Curve
from harness.report.labels import count_tasks, fmt_value, label_of, ordered_tasks
from harness.report.sections.estimates import by_label, curve_panel, final_matrix
from harness.report.studies import STUDIES, Study


def studies(ctx: ReportContext) -> None:
    madpo = [c for c in ctx.curves.values() if c.run.algorithm.lower() == "madpo"]
    for study in STUDIES:
        candidates = [c for c in madpo if set(c.run.variant_overrides) <= {study.key}]
        if not any(study.key in c.run.variant_overrides for c in candidates):
            continue
        groups: dict[str, list[Curve]] = {}
        for c in candidates:
            value = c.run.variant_overrides.get(study.key, c.run.params.get(study.key))
            groups.setdefault(fmt_value(value), []).append(c)
        if len(groups) < 2:
            continue
        _study(ctx, study, groups)


def _study(ctx: ReportContext, study: Study, groups: dict[str, list[Curve]]) -> None:
    """One study from its runs grouped by the studied value (as the value is written)."""
    name = study.name
    values = sorted(groups, key=_value_order)
    by_value = {v: {} for v in values}
    for v in values:
        for c in groups[v]:
            by_value[v].setdefault(c.run.scenario, []).append(c)
    tasks = [
        t
        for t in ordered_tasks({c.run.scenario for v in values for c in groups[v]})
        if all(t in by_value[v] for v in values)
    ]
    if not tasks:
        ctx.warn(f"{study.title}: no scenario has runs of every {name} value; skipped")
        return
    estimates, rows = {}, []
    for v in values:
        scores, early = final_matrix(ctx, by_value[v], tasks)
        if not np.isfinite(scores).any():
            continue
        est = stats.interval_estimate(scores, stats.iqm, ctx.reps.aggregate, ctx.options.seed)
        estimates[v] = est
        rows.append(_row(name, v, scores, len(early), est))
    reference = None
    happo = by_label(ctx.plain, lambda c: label_of(c.run.algorithm)).get(BASELINE, {})
    if happo and all(t in happo for t in tasks):
        scores, _ = final_matrix(ctx, happo, tasks)
        if np.isfinite(scores).any():
            est = stats.interval_estimate(scores, stats.iqm, ctx.reps.aggregate, ctx.options.seed)
            reference = (BASELINE, est)
            rows.append(_row(name, f"{BASELINE} (reference)", scores, 0, est))
    how = (
        f"MADPO runs differing only in {study.key} over {len(tasks)} tasks ({', '.join(tasks)}); final IQM "
        f"of the {ctx.normalizer.label} over the last {FINAL_WINDOW:.0%} of steps, 95% stratified-bootstrap "
        f"CIs ({ctx.reps.aggregate} reps)"
        + ("; dashed line: HAPPO's final IQM on the same tasks." if reference else ".")
    )
    if estimates:
        shown = [v for v in values if v in estimates]
        fig = figures.sensitivity_figure(
            shown,
            [_one_point(estimates[v]) for v in shown],
            name,
            "final IQM, " + ctx.normalizer.short_label,
            study.title,
            reference=None if reference is None else (reference[0], _one_point(reference[1])),
        )
        ctx.save_figure(fig, f"{study.stem}_final", f"{study.title}: final IQM", how)
    lines = {f"MADPO {name}={v}": by_value[v] for v in values}
    panel = curve_panel(ctx, f"IQM over {count_tasks(len(tasks))}", study.stem, lines, tasks, True, stats.iqm)
    if panel is not None:
        fig = figures.curve_figure([panel], ctx.normalizer.short_label, f"{study.title}: IQM across tasks")
        ctx.save_figure(
            fig,
            f"{study.stem}_curves",
            f"{study.title}: IQM curves",
            f"IQM across the same tasks per step, 95% CIs ({ctx.reps.curve} reps per point).",
        )
    ctx.save_table(tables.Table(study.stem, study.title, how, pd.DataFrame(rows)))


def _value_order(value: str) -> tuple[int, float, str]:
    """Numbers in numeric order, then words alphabetically."""
    try:
        return (0, float(value), value)
    except ValueError:
        return (1, 0.0, value)


def _row(name: str, value: str, scores: np.ndarray, stopped_early: int, est: stats.Estimate) -> dict:
    return {
        name: value,
        "runs": int(np.isfinite(scores).sum()),
        "runs stopped early": stopped_early,
        "final IQM": tables.CI(est.point[()], est.low[()], est.high[()]),
    }


def _one_point(est: stats.Estimate) -> stats.Estimate:
    """A scalar estimate as the one-point estimate the sensitivity figure draws."""
    return stats.Estimate(est.point.reshape(1), est.low.reshape(1), est.high.reshape(1), est.reps)
