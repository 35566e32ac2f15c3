"""The incentive section: does MADPO's intrinsic term change the update, and does it take over from the
reward?

It reads the incentive monitor's telemetry (madpo/metrics.py, means over agents): on a few iterations per
run (algo.effect_every) the update is repeated without the term from the same start, and
INCENTIVE_EFFECT = |step with the term - step without| / |step without| says how much the term changes
the actor's parameter step (INCENTIVE_EFFECT_KL: the KL between the two updated policies over the
update's own KL to the rollout policy); on every iteration, the term's gradient norm over the surrogate's
(mean and largest over the update's gradient steps) and the share of samples outside the action box.

Per run, the median of each over the iterations that logged it; per arm and scenario, the median over the
arm's runs. The verdict reads the median effect (thresholds below); logs written before the effect was
measured fall back to the gradient ratio with the rule the report used then, and the verdict says so.
Beside it, the arm's final return and HAPPO's on the same scenario, as the final-score section gives
them (the same runs, the same --metric, the same final score).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from harness.report import figures, tables
from harness.report.context import BASELINE, FINAL, RETURNS, ReportContext
from harness.report.curves import Curve
from harness.report.labels import label_of, ordered_tasks
from harness.report.runs import RunRecord
from harness.report.sections.estimates import finished_finals
from madpo import metrics as M

STEM = "incentive_strength"
TITLE = "Incentive strength"

# The verdict's thresholds, on the arm's median effect: |step with - step without| / |step without|.
# Adam normalises each parameter's step, so the effect grows with the term's share of the gradient but
# stays well below it: on HalfCheetah-6x1 (iterations 1-9, seed 101) a gradient ratio of 1.5 (sigma = 1)
# gave an effect of 0.44, 0.14 (sigma = 2) gave 0.055, 0.03 (sigma = 3) gave 0.013 and 4e-4 (sigma = 10)
# gave 3e-4. DOMINANT_EFFECT is where the term's gradient is about the reward's (ratio ~1).
NEGLIGIBLE_EFFECT = 0.01  # below: the term changes the update by less than 1 %, MADPO updates as HAPPO
DOMINANT_EFFECT = 0.3  # at or above: the term's pull is about the reward's, and it steers the update
# Saturated, whatever the effect: at least this median share of the samples lies outside the action box
# (executed-action kernels clamp them, so they give the term no gradient), or the gradient ratio is zero.
SATURATED_OUTSIDE_BOX = 0.5
# Logs without an effect field (written before the effect was measured): the gradient-ratio rule the
# report used for them, negligible below NEGLIGIBLE_GRAD_RATIO and dominant above DOMINANT_GRAD_RATIO.
NEGLIGIBLE_GRAD_RATIO = 1e-6
DOMINANT_GRAD_RATIO = 1.0

NEGLIGIBLE = f"negligible: the term changes the update by less than {NEGLIGIBLE_EFFECT * 100:g} %"
DOMINANT = f"dominant: the term changes the update by {DOMINANT_EFFECT * 100:g} % or more, as the reward does"
SATURATED = "saturated: its samples lie outside the action box, where the term has no gradient"
ACTS = "acts"
FROM_GRAD_RATIO = "from the gradient ratio (the logs predate the effect measurement)"

# The telemetry read, and the table's column for each (median over iterations, then over runs).
FIELDS = {
    M.INCENTIVE_EFFECT: "effect (median)",
    M.INCENTIVE_EFFECT_KL: "effect KL ratio (median)",
    M.INCENTIVE_GRAD_RATIO: "grad ratio (median)",
    M.INCENTIVE_GRAD_RATIO_MAX: "grad ratio max (median)",
    M.OUTSIDE_BOX: "outside the box (median)",
}


def verdict(effect: float, grad_ratio: float = np.nan, outside: float = np.nan) -> str:
    """What an arm's incentive does, from its median effect, gradient ratio and share of samples outside
    the action box (NaN: not logged). Without an effect, the gradient ratio decides, and the text says so."""
    if outside >= SATURATED_OUTSIDE_BOX:  # False for NaN
        return SATURATED
    if grad_ratio == 0.0:
        return SATURATED if np.isfinite(effect) else f"{SATURATED}, {FROM_GRAD_RATIO}"
    if np.isfinite(effect):
        if effect < NEGLIGIBLE_EFFECT:
            return NEGLIGIBLE
        return DOMINANT if effect >= DOMINANT_EFFECT else ACTS
    if not np.isfinite(grad_ratio):
        return "n/a"
    if grad_ratio < NEGLIGIBLE_GRAD_RATIO:
        said = f"negligible: the term's gradient is below {NEGLIGIBLE_GRAD_RATIO:g} of the surrogate's"
    elif grad_ratio > DOMINANT_GRAD_RATIO:
        said = "dominant: the term's gradient is larger than the surrogate's"
    else:
        said = ACTS
    return f"{said}, {FROM_GRAD_RATIO}"


def incentive(ctx: ReportContext) -> None:
    """incentive_strength: the figure of the effect (or gradient ratio) per scenario and the table."""
    per_run, steps = _telemetry(ctx)
    if per_run.empty:
        return
    runs = {r.key: r for r in ctx.data.runs}
    arms: dict[tuple[str, str], list[RunRecord]] = {}
    for key in per_run.index:
        run = runs[key]
        arms.setdefault((run.scenario, ctx.arm(run)), []).append(run)
    order = {t: i for i, t in enumerate(ordered_tasks({s for s, _ in arms}))}
    keys = sorted(arms, key=lambda k: (order[k[0]], figures.label_order(k[1])))
    rows = []
    for scenario, arm in keys:
        members = arms[scenario, arm]
        logged = per_run.loc[[r.key for r in members]]
        medians = {name: _median(logged[name].to_numpy(dtype=float)) for name in FIELDS}
        said = verdict(medians[M.INCENTIVE_EFFECT], medians[M.INCENTIVE_GRAD_RATIO], medians[M.OUTSIDE_BOX])
        final, n_final = _final(ctx, [ctx.curves[r.key] for r in members if r.key in ctx.curves])
        happo, n_happo = _final(ctx, _baseline(ctx, scenario, members))
        rows.append(
            {
                "scenario": scenario,
                "arm": arm,
                "runs": len(members),
                **{column: medians[name] for name, column in FIELDS.items()},
                "final return": final,
                "finished runs": n_final,
                f"{BASELINE} final return": happo,
                f"{BASELINE} finished runs": n_happo,
                "verdict": said,
            }
        )
        if not said.startswith((ACTS, "n/a")):
            measured = (
                f"median effect {medians[M.INCENTIVE_EFFECT]:.3g}"
                if np.isfinite(medians[M.INCENTIVE_EFFECT])
                else f"median gradient ratio {medians[M.INCENTIVE_GRAD_RATIO]:.3g}"
            )
            if said.startswith(SATURATED):
                measured += f", median share outside the box {medians[M.OUTSIDE_BOX]:.2f}"
            ctx.warn(f"{arm} on {scenario}: incentive {said} ({measured})")
    _figure(ctx, steps, keys)
    ctx.save_table(
        tables.Table(
            STEM,
            TITLE,
            "Per run, the median over the iterations that logged it of: the effect |step with the term - "
            "step without| / |step without| (the update repeated without the term from the same start, "
            "every algo.effect_every iterations), its KL ratio KL(updated without || with) / KL(rollout "
            "policy || updated with), the term's gradient norm over the surrogate's (mean and largest over "
            "the update's gradient steps) and the share of samples outside the action box; means over "
            "agents (logs written before the effect was measured have the gradient ratio of each agent's "
            "first gradient step only). Per arm and scenario: the median over its runs. Verdict: saturated "
            "with at least "
            f"{SATURATED_OUTSIDE_BOX:.0%} of the samples outside the box or a zero gradient ratio, else "
            f"negligible below a median effect of {NEGLIGIBLE_EFFECT:g}, dominant from "
            f"{DOMINANT_EFFECT:g}, acts between; for logs without the effect, from the gradient ratio "
            f"(negligible below {NEGLIGIBLE_GRAD_RATIO:g}, dominant above {DOMINANT_GRAD_RATIO:g}), as the "
            f"verdict says. Final return: {RETURNS[ctx.metric]}; each run's final score "
            f"({FINAL[ctx.metric]}), mean over the finished runs as in the final-return table; "
            f"{BASELINE}'s over its runs without overrides on the same scenario.",
            pd.DataFrame(rows),
        )
    )


def _telemetry(ctx: ReportContext) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(run key x FIELDS: each run's median over the iterations that logged a finite value), (the logged
    values, one row per run, field and step, for the figure), over the runs that logged an effect or a
    gradient ratio; both empty when none did."""
    tidy = ctx.data.tidy
    rows = tidy[tidy["metric"].isin(list(FIELDS))]
    values = rows["value"].to_numpy(dtype=float)
    rows, values = rows[np.isfinite(values)], values[np.isfinite(values)]
    frame = pd.DataFrame(
        {
            "key": (rows["sweep"].astype(str) + "/" + rows["cell"].astype(str)).to_numpy(),
            "metric": rows["metric"].astype(str).to_numpy(),
            "step": rows["step"].to_numpy(dtype=float),
            "value": values,
        }
    )
    measured = frame.loc[frame["metric"].isin([M.INCENTIVE_EFFECT, M.INCENTIVE_GRAD_RATIO]), "key"]
    frame = frame[frame["key"].isin(set(measured))]
    if frame.empty:
        return pd.DataFrame(), frame
    per_run = frame.groupby(["key", "metric"])["value"].median().unstack("metric")
    return per_run.reindex(columns=list(FIELDS)), frame


def _median(values: np.ndarray) -> float:
    """The median of the finite values; NaN when there is none (no run logged the field)."""
    values = values[np.isfinite(values)]
    return float(np.median(values)) if values.size else np.nan


def _final(ctx: ReportContext, curves: list[Curve]) -> tuple[float, int]:
    """The mean final score of the finished runs among `curves`, and how many they are."""
    done = finished_finals(ctx, curves)
    return (float(np.mean(done)) if done.size else np.nan), int(done.size)


def _baseline(ctx: ReportContext, scenario: str, members: list[RunRecord]) -> list[Curve]:
    """HAPPO's runs without overrides on the scenario, at the arm's budgets when the report mixes budgets."""
    budgets = {r.budget_steps for r in members}
    return [
        c
        for c in ctx.plain
        if label_of(c.run.algorithm) == BASELINE
        and c.run.scenario == scenario
        and (not ctx.mixed_budgets or c.run.budget_steps in budgets)
    ]


def _figure(ctx: ReportContext, steps: pd.DataFrame, keys: list[tuple[str, str]]) -> None:
    """Per scenario, each arm's median over runs against env steps of its effect, or of its gradient
    ratio where the scenario's logs have no effect, with the verdict's thresholds."""
    arm_of = {r.key: ctx.arm(r) for r in ctx.data.runs}
    steps = steps.assign(arm=steps["key"].map(arm_of))
    scenario_of = {r.key: r.scenario for r in ctx.data.runs}
    steps = steps.assign(scenario=steps["key"].map(scenario_of))
    panels = []
    for scenario in dict.fromkeys(s for s, _ in keys):
        here = steps[steps["scenario"] == scenario]
        effect = here[here["metric"] == M.INCENTIVE_EFFECT]
        if not effect.empty:
            shown, ylabel = effect, "effect on the update (median)"
            levels = [(NEGLIGIBLE_EFFECT, "negligible below"), (DOMINANT_EFFECT, "dominant from")]
        else:
            shown = here[here["metric"] == M.INCENTIVE_GRAD_RATIO]
            ylabel = "gradient ratio (no effect logged)"
            levels = [(NEGLIGIBLE_GRAD_RATIO, "negligible below"), (DOMINANT_GRAD_RATIO, "dominant above")]
        lines = {}
        for arm, rows in shown.groupby("arm"):
            median = rows.groupby("step")["value"].median()
            lines[arm] = (median.index.to_numpy(dtype=float), median.to_numpy(dtype=float))
        missing = sorted({a for s, a in keys if s == scenario} - set(lines), key=figures.label_order)
        note = f"no effect logged: {', '.join(missing)}" if missing else ""
        panels.append(figures.LogPanel(scenario, ylabel, lines, levels, note))
    fig = figures.log_figure(panels, "Incentive strength: median over runs")
    ctx.save_figure(
        fig,
        STEM,
        TITLE,
        "Per scenario and arm, the median over its runs of the incentive's effect on the update (|step "
        "with the term - step without| / |step without|, on the iterations where the update is repeated "
        "without it), against environment steps, log scale; dotted: negligible below "
        f"{NEGLIGIBLE_EFFECT:g}, dashed: dominant from {DOMINANT_EFFECT:g}. A scenario whose logs have no "
        "effect (written before it was measured) shows the gradient ratio instead, with its thresholds "
        f"({NEGLIGIBLE_GRAD_RATIO:g}, {DOMINANT_GRAD_RATIO:g}), as its axis says. Values of zero are not "
        "drawn (the table has them).",
    )
