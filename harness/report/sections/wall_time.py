"""The wall-time section (paper Table 5): each arm's measured env steps per second per task, and the time
the paper's MA-MuJoCo budget would take at that rate, also relative to HAPPO."""

from __future__ import annotations

import numpy as np
import pandas as pd

from harness.report import figures, tables
from harness.report.context import BASELINE, ReportContext
from harness.report.labels import ordered_tasks
from madpo import metrics

PAPER_STEPS = 10_000_000  # Table 5 extrapolates to the paper's MA-MuJoCo budget
PAPER_STEPS_LABEL = "1e7"


def wall_time(ctx: ReportContext) -> None:
    tidy = ctx.data.tidy
    sps = tidy[tidy["metric"] == metrics.STEPS_PER_S]
    # Every run counts, per arm, whether or not an episode has ended yet.
    arm_of = {r.key: ctx.arm(r) for r in ctx.data.runs}
    sps = sps.assign(arm=(sps["sweep"].astype(str) + "/" + sps["cell"].astype(str)).map(arm_of))
    if sps.empty:
        return
    rows = []
    for (arm, scenario), frame in sps.groupby(["arm", "scenario"], observed=True):
        per_run = []
        for _, run in frame.groupby(["sweep", "cell"], observed=True):
            run = run.sort_values("iteration")
            steps = run["step"].to_numpy(dtype=float)
            rate = run["value"].to_numpy(dtype=float)
            delta = np.diff(steps, prepend=0.0 if run["iteration"].iloc[0] <= 1 else np.nan)
            ok = np.isfinite(delta) & np.isfinite(rate) & (rate > 0) & (delta > 0)
            if ok.any():
                per_run.append(delta[ok].sum() / (delta[ok] / rate[ok]).sum())
        if per_run:
            rows.append(
                {"task": scenario, "algorithm": arm, "runs": len(per_run), "sps": float(np.mean(per_run))}
            )
    if not rows:
        return
    frame = pd.DataFrame(rows)
    frame["seconds"] = PAPER_STEPS / frame["sps"]
    happo = frame[frame["algorithm"] == BASELINE].set_index("task")
    frame["sps vs HAPPO"] = [
        r.sps / happo.loc[r.task, "sps"] if r.task in happo.index else np.nan for r in frame.itertuples()
    ]
    frame["time vs HAPPO"] = [
        r.seconds / happo.loc[r.task, "seconds"] if r.task in happo.index else np.nan
        for r in frame.itertuples()
    ]
    how = (
        f"Time for the paper's {PAPER_STEPS_LABEL} env steps = {PAPER_STEPS_LABEL} / measured env steps "
        "per wall second; a run's rate is its env steps over the summed iteration times (steps / steps_per_s "
        "of each iteration record: rollout and update, not start-up or resume), averaged over runs. Measured "
        "on this report's machines with however many runs shared them, so ratios to HAPPO are the "
        "comparable numbers."
    )
    algos = sorted(frame["algorithm"].unique(), key=figures.label_order)
    wide = []
    for task in ordered_tasks(set(frame["task"])):
        row = {"task": task, "training steps": f"{PAPER_STEPS_LABEL}"}
        for a in algos:
            hit = frame[(frame["task"] == task) & (frame["algorithm"] == a)]
            row[a] = (
                f"{tables.fmt_duration(hit['seconds'].iloc[0])} ({hit['time vs HAPPO'].iloc[0]:.2f}x)"
                if not hit.empty
                else "-"
            )
        wide.append(row)
    ctx.save_table(
        tables.Table(
            "table5_walltime",
            "Wall time (paper Table 5)",
            how + " Cells: extrapolated time (time relative to HAPPO).",
            pd.DataFrame(wide),
        )
    )
    long = frame.assign(
        **{
            "env steps/s": frame["sps"].round(1),
            f"time for {PAPER_STEPS_LABEL}": frame["seconds"].map(tables.fmt_duration),
        }
    )[
        [
            "task",
            "algorithm",
            "runs",
            "env steps/s",
            "sps vs HAPPO",
            f"time for {PAPER_STEPS_LABEL}",
            "time vs HAPPO",
        ]
    ]
    ctx.save_table(tables.Table("table5_throughput", "Throughput per algorithm and task", how, long))
