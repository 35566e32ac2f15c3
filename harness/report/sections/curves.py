"""The return-curve figures: per-task curves of every arm (paper Fig. 2 and 7), and with --iqm the IQM of
normalised return across groups of tasks (paper Fig. 4)."""

from __future__ import annotations

from harness.report import figures, stats
from harness.report.context import GRID_POINTS, RETURNS, ReportContext
from harness.report.labels import count_tasks, ordered_tasks
from harness.report.sections.estimates import arm_lines, curve_panel
from madpo.envs.catalog import MAMUJOCO_SCENARIOS

DEXHANDS_PREFIX = "MuJoCo-ShadowHand"
PANEL_GROUPS = (("Ant", "Ant-"), ("HalfCheetah", "HalfCheetah-"), ("Walker2d", "Walker2d-"))


def per_task_curves(ctx: ReportContext) -> None:
    """fig2_task_curves: one panel per task, raw returns, mean over runs per arm."""
    lines = arm_lines(ctx)
    tasks = ordered_tasks({c.run.scenario for c in ctx.main})
    panels = [
        p
        for t in tasks
        if (p := curve_panel(ctx, t, "fig2_task_curves", lines, [t], False, stats.mean)) is not None
    ]
    if not panels:
        return
    kind = "evaluation return" if ctx.metric == "eval" else "training episode return"
    fig = figures.curve_figure(panels, kind, f"{kind.capitalize()} per task, mean over runs with 95% CI")
    ctx.save_figure(
        fig,
        "fig2_task_curves",
        "Per-task return curves (paper Fig. 2 and 7)",
        f"{RETURNS[ctx.metric]}, raw (not normalised), of every arm (an algorithm and the overrides that "
        f"set its runs apart, as labelled), interpolated on a "
        f"{GRID_POINTS}-point step grid inside each run's own range (never extrapolated); line: mean over "
        f"runs, band: 95% stratified-bootstrap CI ({ctx.reps.curve} reps per point). Runs reaching each "
        "point: coverage_curves.csv. A run that failed part-way counts up to its failure, where an x "
        "marks its last point.",
    )


def iqm_curves(ctx: ReportContext) -> None:
    """fig4_iqm: IQM of normalised return over all MA-MuJoCo tasks, each robot's tasks, and the DexHands
    ports, per arm."""
    lines = arm_lines(ctx)
    present = {c.run.scenario for c in ctx.main}
    groups = [
        (
            f"All MA-MuJoCo ({count_tasks(len([t for t in MAMUJOCO_SCENARIOS if t in present]))})",
            [t for t in MAMUJOCO_SCENARIOS if t in present],
        )
    ]
    for name, prefix in PANEL_GROUPS:
        groups.append(
            (
                f"{name} ({count_tasks(len([t for t in present if t.startswith(prefix)]))})",
                [t for t in MAMUJOCO_SCENARIOS if t in present and t.startswith(prefix)],
            )
        )
    dex = sorted(t for t in present if t.startswith(DEXHANDS_PREFIX))
    groups.append((f"Bi-DexHands MuJoCo ports ({count_tasks(len(dex))})", dex))
    # A group of the same tasks as one before it would be the same panel again (one task: "All MA-MuJoCo"
    # and its robot's): drawn once, under the first group's title.
    drawn: list[list[str]] = []
    panels = []
    for title, tasks in groups:
        if not tasks or tasks in drawn:
            continue
        drawn.append(tasks)
        if (panel := curve_panel(ctx, title, "fig4_iqm", lines, tasks, True, stats.iqm)) is not None:
            panels.append(panel)
    if not panels:
        return
    fig = figures.curve_figure(panels, ctx.normalizer.short_label, "IQM of normalised return across tasks")
    ctx.save_figure(
        fig,
        "fig4_iqm",
        "IQM of normalised return against environment steps (paper Fig. 4)",
        f"{RETURNS[ctx.metric]}: IQM over all runs and tasks of the panel of the {ctx.normalizer.label}, "
        f"per step of a {GRID_POINTS}-point grid (runs interpolated inside their own range only); band: "
        f"95% stratified-bootstrap CI (rliable's resampling, {ctx.reps.curve} reps per point). Runs "
        "reaching each point: coverage_curves.csv; x: the last point of a run that failed part-way.",
    )
