"""The report's incentive-strength section: does MADPO's intrinsic term act, and does it take over?

For every arm that logs `incentive/grad_ratio` (the norm of the incentive's gradient over the clipped
surrogate's, on each agent's first gradient step; madpo/algos/base.py incentive_strength), one panel per
scenario of its median over runs against env steps, a table of the per-run medians, and a warning where
the incentive is negligible ("MADPO equals HAPPO here") or dominant (it, not the reward, steers).
"""

from __future__ import annotations

from collections.abc import Callable

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from harness.report import tables
from harness.report.load import ReportData, RunRecord
from madpo import metrics as M

EPISODE_RETURN = "episode/return"  # the tidy table's name of the episode topic's return
FINAL_WINDOW = 0.1  # as the report's final scores: the last 10 % of a run's steps

STEM = "incentive_strength"
TITLE = "Incentive strength"


def arm_label(run: RunRecord) -> str:
    """The algorithm plus the overrides that set the run apart, e.g. 'MADPO sigma=1'."""
    parts = [
        f"{key.rsplit('.', 1)[-1]}={_fmt(value)}" for key, value in sorted(run.variant_overrides.items())
    ]
    return " ".join([run.algorithm.upper(), *parts])


def _fmt(value: object) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def arm_order(label: str) -> tuple:
    """Arms by algorithm, then by their override values as numbers where they are numbers (sigma=3 < 10)."""
    key: list[tuple[int, float, str]] = []
    for part in label.split(" "):
        name, _, value = part.partition("=")
        try:
            key.append((0, float(value), name))
        except ValueError:
            key.append((1, 0.0, part))
    return tuple(key)


def verdict(median_ratio: float, median_outside: float = float("nan")) -> str:
    """What an arm's incentive does, from its median gradient ratio and share of samples outside the box.

    A gradient of exactly zero (logs written before incentive/outside_box existed) or most samples outside
    the action box is saturation: the clamped samples carry no gradient, whatever the term's size.
    """
    if not np.isfinite(median_ratio):
        return "n/a"
    if median_ratio == 0.0 or median_outside >= M.SATURATED_OUTSIDE_BOX:
        return "saturated: its samples lie outside the action box, where it has no gradient"
    if median_ratio < M.NEGLIGIBLE_GRAD_RATIO:
        return "negligible: MADPO equals HAPPO here"
    if median_ratio > M.DOMINANT_GRAD_RATIO:
        return "dominant: the incentive, not the reward, steers"
    return "acts"


def strength_frames(data: ReportData) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(per step: scenario, arm, step, median grad ratio over runs), (per run: its medians over the run)."""
    tidy = data.tidy
    wanted = tidy[tidy["metric"].isin([M.INCENTIVE_GRAD_RATIO, M.INCENTIVE_SHARE, M.OUTSIDE_BOX])]
    if wanted.empty:
        return pd.DataFrame(), pd.DataFrame()
    arms = {(r.sweep, r.cell): arm_label(r) for r in data.runs}
    frame = wanted.assign(
        arm=[arms.get((s, c), "?") for s, c in zip(wanted["sweep"], wanted["cell"], strict=True)],
        metric=wanted["metric"].astype(str),
        scenario=wanted["scenario"].astype(str),
    )
    ratio = frame[frame["metric"] == M.INCENTIVE_GRAD_RATIO]
    curves = ratio.groupby(["scenario", "arm", "step"], sort=True)["value"].median().reset_index()
    per_run = (
        frame.groupby(["scenario", "arm", "sweep", "cell", "metric"], observed=True)["value"]
        .median()
        .unstack("metric")
        .reset_index()
    )
    return curves, per_run


def final_returns(data: ReportData, window: float = FINAL_WINDOW) -> dict[tuple[str, str], float]:
    """(scenario, arm) -> median over runs of the mean episode return over a run's last `window` of steps."""
    tidy = data.tidy
    episodes = tidy[tidy["metric"].astype(str) == EPISODE_RETURN]
    arms = {(r.sweep, r.cell): (r.scenario, arm_label(r)) for r in data.runs}
    finals: dict[tuple[str, str], list[float]] = {}
    for (sweep, cell), run in episodes.groupby(["sweep", "cell"], observed=True):
        last = run[run["step"] >= (1.0 - window) * run["step"].max()]
        if (sweep, cell) in arms and not last.empty:
            finals.setdefault(arms[sweep, cell], []).append(float(last["value"].mean()))
    return {key: float(np.median(values)) for key, values in finals.items()}


def strength_figure(curves: pd.DataFrame, scenarios: list[str]) -> Figure:
    cols = min(len(scenarios), 3)
    rows = -(-len(scenarios) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.4 * rows + 0.9), squeeze=False)
    arms = sorted(curves["arm"].unique(), key=arm_order)
    # arms of one algorithm differ by a value (sigma=0.3 ... 1000): one sequential colour map, in order
    cmap = plt.get_cmap("viridis")
    colors = {arm: cmap(k / max(len(arms) - 1, 1) * 0.9) for k, arm in enumerate(arms)}
    for ax, scenario in zip(axes.flat, scenarios, strict=False):
        for arm in arms:
            line = curves[(curves["scenario"] == scenario) & (curves["arm"] == arm)]
            if not line.empty:
                ax.plot(line["step"], line["value"].clip(lower=1e-12), label=arm, color=colors[arm], lw=1.3)
        ax.axhline(M.DOMINANT_GRAD_RATIO, color="k", ls="--", lw=0.8)
        ax.axhline(M.NEGLIGIBLE_GRAD_RATIO, color="k", ls=":", lw=0.8)
        ax.set_yscale("log")
        ax.set_title(scenario, fontsize=10)
        ax.set_xlabel("env steps")
        ax.set_ylabel("|grad incentive| / |grad surrogate|")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(scenarios) :]:
        ax.set_visible(False)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 4), fontsize=8, frameon=False)
    fig.suptitle(
        "Incentive strength: median over runs (dashed: dominant above 1; dotted: negligible below 1e-6)"
    )
    fig.tight_layout(rect=(0, 0.12 if len(labels) > 4 else 0.08, 1, 0.95))
    return fig


def incentive_section(
    data: ReportData,
    save_figure: Callable[[Figure, str, str, str], None],
    save_table: Callable[[tables.Table], None],
    warn: Callable[[str], None],
) -> None:
    curves, per_run = strength_frames(data)
    if curves.empty:
        return
    scenarios = sorted(curves["scenario"].unique())
    save_figure(
        strength_figure(curves, scenarios),
        STEM,
        TITLE,
        "Norm of the intrinsic term's gradient over the clipped surrogate's (with its entropy bonus), "
        "both with respect to the actor's parameters on each agent's first gradient step of an iteration, "
        "mean over agents; line: median over the arm's runs per iteration.",
    )
    finals = final_returns(data)
    rows = []
    groups = per_run.groupby(["scenario", "arm"], sort=True)
    for (scenario, arm), group in sorted(groups, key=lambda item: (item[0][0], arm_order(item[0][1]))):
        ratio = float(group[M.INCENTIVE_GRAD_RATIO].median()) if M.INCENTIVE_GRAD_RATIO in group else np.nan
        share = float(group[M.INCENTIVE_SHARE].median()) if M.INCENTIVE_SHARE in group else np.nan
        outside = float(group[M.OUTSIDE_BOX].median()) if M.OUTSIDE_BOX in group else np.nan
        said = verdict(ratio, outside)
        rows.append(
            {
                "scenario": scenario,
                "arm": arm,
                "runs": len(group),
                "grad ratio (median)": ratio,
                "loss share (median)": share,
                "outside the box (median)": outside,
                "final return (median)": finals.get((scenario, arm), np.nan),
                "HAPPO final return (median)": finals.get((scenario, "HAPPO"), np.nan),
                "verdict": said,
            }
        )
        if said not in ("acts", "n/a"):
            warn(f"{arm} on {scenario}: incentive {said} (median gradient ratio {ratio:.3g})")
    save_table(
        tables.Table(
            STEM,
            TITLE,
            "Per run: the median over its iterations of the incentive's gradient ratio and of its share "
            "|incentive| / (|surrogate| + |incentive|) of the actor loss, and of the share of its samples "
            "outside the action box; per arm and scenario: the median over runs. Negligible below "
            f"{M.NEGLIGIBLE_GRAD_RATIO:g}, dominant above {M.DOMINANT_GRAD_RATIO:g}, saturated with a zero "
            f"gradient or at least {M.SATURATED_OUTSIDE_BOX:.0%} of the samples outside the box. Final "
            f"return: a run's mean episode return over its last {FINAL_WINDOW:.0%} of steps, median over "
            "runs; HAPPO's from the HAPPO runs without overrides on the same scenario.",
            pd.DataFrame(rows),
        )
    )
