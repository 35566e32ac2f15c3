"""The paired section: for each (--main arm, baseline arm) pair of the probability of improvement, the runs
of the two arms matched by seed on each task of the final aggregates, the per-seed differences of their
final scores, and what the study could have detected from the spread it observed.

Arms of one seed share that seed's draws (initial weights, environment randomness), so the seed-to-seed
spread that the unpaired aggregates carry cancels in a per-seed difference. Scores are the final-score
section's: each finished run's ctx.final, normalised as the aggregates normalise it.

A minimum detectable effect (MDE) is the smallest true difference a two-sided 5 % test on an estimate finds
with 80 % power: (z_0.975 + z_0.80) x SE, SE the estimate's bootstrap standard error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from harness.report import figures, stats, tables
from harness.report.context import FINAL, ReportContext
from harness.report.curves import Curve
from harness.report.labels import count_tasks
from harness.report.references import REFERENCE_SWEEP
from harness.report.sections.estimates import arm_lines

TITLE = "Paired per-seed differences and minimum detectable effects"
TABLE = "table_paired"
FIGURE = "fig_paired"
MIN_PAIRS = 2  # pairs a task needs for an interval of its own and a place in the across-task row
ALPHA = 0.05  # the two-sided test the MDE is for
POWER = 0.8
MDE_FACTOR = float(stats.minimum_detectable_effect(1.0, ALPHA, POWER))  # 2.80


@dataclass
class TaskPairs:
    """One task's runs of two arms matched by seed: their normalised final scores in seed order."""

    task: str
    seeds: list[int]
    main: np.ndarray
    baseline: np.ndarray
    runs: int  # runs with returns of either arm on the task, paired or not

    @property
    def differences(self) -> np.ndarray:
        return self.main - self.baseline

    @property
    def unpaired(self) -> int:
        return self.runs - 2 * len(self.seeds)


@dataclass
class Comparison:
    """One pair of arms: its tasks' pairs, per task (None below MIN_PAIRS) the paired mean difference and
    the IQM difference, and the same over the tasks with MIN_PAIRS pairs or more (None when none has)."""

    main: str
    baseline: str
    tasks: list[TaskPairs]
    paired: list[stats.Estimate | None]
    iqm: list[stats.Estimate | None]
    included: list[TaskPairs]
    overall_paired: stats.Estimate | None
    overall_iqm: stats.Estimate | None

    @property
    def pairs(self) -> int:
        return sum(len(t.seeds) for t in self.tasks)

    @property
    def title(self) -> str:
        return f"{self.main} − {self.baseline}"


def paired(ctx: ReportContext) -> None:
    if not ctx.aggregate_tasks:
        _skip(ctx, "no final aggregates (no task has a finished run of every plain arm)")
        return
    if not ctx.compared:
        _skip(ctx, "no --main arm with a baseline arm to compare (see the probability of improvement)")
        return
    lines = arm_lines(ctx)
    notes, comparisons = [], []
    for arm, other in ctx.compared:
        references = [a for a in (arm, other) if _is_reference(lines.get(a, {}))]
        if references:
            notes.append(
                f"{arm} − {other}: not paired; {', '.join(references)} is a reference curve from another "
                "code base, whose seeds share no draws with the runs"
            )
            continue
        comparison = _compare(ctx, arm, other, lines)
        if comparison.pairs == 0:
            notes.append(
                f"{arm} − {other}: no seed has finished runs of both arms on the tasks of the final "
                f"aggregates ({_unpaired(comparison)} runs unpaired)"
            )
            continue
        comparisons.append(comparison)
    if not comparisons:
        _skip(ctx, "; ".join(notes) if notes else "no pair of arms to compare")
        return
    ctx.summary += [_in_words(ctx, c) for c in comparisons] + notes
    _table(ctx, comparisons)
    _figure(ctx, comparisons)


def _skip(ctx: ReportContext, why: str) -> None:
    ctx.sections.append(f"### {TITLE}\n\nSkipped: {why}.\n")


def _is_reference(by_task: dict[str, list[Curve]]) -> bool:
    return any(c.run.sweep == REFERENCE_SWEEP for curves in by_task.values() for c in curves)


def _unpaired(comparison: Comparison) -> int:
    return sum(t.unpaired for t in comparison.tasks)


def match_by_seed(ctx: ReportContext, task: str, main: list[Curve], baseline: list[Curve]) -> TaskPairs:
    """The seeds with exactly one finished run of each arm on `task`, and those runs' normalised final
    scores. A run that did not finish, whose seed the other arm has no finished run of, or that shares
    its seed with another finished run of its arm (which of them pairs is not defined) is in no pair."""

    def finished(curves: list[Curve]) -> dict[int, float]:
        by_seed: dict[int, list[float]] = {}
        for curve in curves:
            score = ctx.final(curve)
            if np.isfinite(score):
                by_seed.setdefault(curve.run.seed, []).append(score)
        return {seed: scores[0] for seed, scores in by_seed.items() if len(scores) == 1}

    a, x = finished(main), finished(baseline)
    seeds = sorted(set(a) & set(x))

    def scores(of: dict[int, float]) -> np.ndarray:
        return ctx.normalizer(task, np.array([of[s] for s in seeds], dtype=float))

    return TaskPairs(task, seeds, scores(a), scores(x), len(main) + len(baseline))


def _compare(
    ctx: ReportContext, arm: str, other: str, lines: dict[str, dict[str, list[Curve]]]
) -> Comparison:
    reps, seed = ctx.reps.aggregate, ctx.options.seed
    tasks = [
        match_by_seed(ctx, t, lines.get(arm, {}).get(t, []), lines.get(other, {}).get(t, []))
        for t in ctx.aggregate_tasks
    ]
    paired_est, iqm_est = [], []
    for t in tasks:
        if len(t.seeds) < MIN_PAIRS:
            paired_est.append(None)
            iqm_est.append(None)
            continue
        paired_est.append(stats.interval_estimate(t.differences[:, None], stats.mean, reps, seed))
        iqm_est.append(
            stats.paired_interval_estimate(
                t.main[:, None], t.baseline[:, None], stats.difference(stats.iqm), reps, seed
            )
        )
    included = [t for t in tasks if len(t.seeds) >= MIN_PAIRS]
    overall_paired = overall_iqm = None
    if included:
        main, baseline = _matrix([t.main for t in included]), _matrix([t.baseline for t in included])
        # the mean over tasks of each task's mean difference, paired seeds resampled within each task
        overall_paired = stats.interval_estimate(main - baseline, stats.mean, reps, seed)
        overall_iqm = stats.paired_interval_estimate(main, baseline, stats.difference(stats.iqm), reps, seed)
    return Comparison(arm, other, tasks, paired_est, iqm_est, included, overall_paired, overall_iqm)


def _matrix(columns: list[np.ndarray]) -> np.ndarray:
    """[pairs, tasks], NaN below a task's last pair."""
    out = np.full((max(len(c) for c in columns), len(columns)), np.nan)
    for j, column in enumerate(columns):
        out[: len(column), j] = column
    return out


def _ci(est: stats.Estimate | None, pairs: int) -> tables.CI | str:
    if est is None:
        return f"n/a ({pairs} pair{'' if pairs == 1 else 's'})"
    return tables.CI(float(est.point), float(est.low), float(est.high))


def _mde(est: stats.Estimate | None) -> float:
    return float(stats.minimum_detectable_effect(est.se, ALPHA, POWER)) if est is not None else np.nan


def _row(c: Comparison, task: str, pairs: int, unpaired: int, paired_est, iqm_est) -> dict:
    return {
        "A": c.main,
        "X": c.baseline,
        "task": task,
        "pairs": pairs,
        "runs unpaired": unpaired,
        "mean paired difference": _ci(paired_est, pairs),
        "IQM difference": _ci(iqm_est, pairs),
        "MDE of the IQM difference": _mde(iqm_est),
        "MDE of the paired difference": _mde(paired_est),
    }


def _across(c: Comparison) -> str:
    return f"across {count_tasks(len(c.included))}"


def _table(ctx: ReportContext, comparisons: list[Comparison]) -> None:
    rows = []
    for c in comparisons:
        for t, paired_est, iqm_est in zip(c.tasks, c.paired, c.iqm, strict=True):
            rows.append(_row(c, t.task, len(t.seeds), t.unpaired, paired_est, iqm_est))
        rows.append(
            _row(
                c,
                _across(c),
                sum(len(t.seeds) for t in c.included),
                sum(t.runs for t in c.tasks) - 2 * sum(len(t.seeds) for t in c.included),
                c.overall_paired,
                c.overall_iqm,
            )
        )
    ctx.save_table(tables.Table(TABLE, TITLE, _caption(ctx), pd.DataFrame(rows)))


def _caption(ctx: ReportContext) -> str:
    reps = ctx.reps.aggregate
    return (
        "For each pair of arms A (--main) and X (--baselines) that the probability of improvement compares, "
        f"over the tasks of the final aggregates ({', '.join(ctx.aggregate_tasks)}). Final score of a run: "
        f"{FINAL[ctx.metric]}, as {ctx.normalizer.label}. A pair: A's and X's finished runs of one seed on "
        "one task (runs of one seed share its initial weights and environment randomness); runs unpaired: "
        "runs of either arm on the task(s) in no pair (unfinished, their seed without a finished run of "
        "the other arm, or one of two finished runs of one seed), left out of every column. Mean paired "
        "difference: the mean over pairs of A's score minus X's, with a 95% percentile bootstrap CI over "
        f"paired seeds ({reps} reps, seed {ctx.options.seed}); across tasks: the mean of the per-task mean "
        "differences, its CI from a bootstrap of paired seeds stratified by task. IQM difference: the IQM "
        "of A's paired runs minus the IQM of X's (the same runs as the paired columns), 95% CI from a "
        "stratified bootstrap resampling each arm's runs independently within each task (rliable's "
        f"interval for a difference, {reps} reps). MDE (minimum detectable effect): the smallest true "
        f"difference a two-sided {ALPHA:.0%} test detects with {POWER:.0%} power, MDE = (z_0.975 + z_0.80) "
        f"x SE = {MDE_FACTOR:.2f} x SE, SE the estimate's bootstrap standard error (the standard deviation "
        f"of its bootstrap replications). A task with fewer than {MIN_PAIRS} pairs gets no interval and is "
        "left out of the across-task row."
    )


def _figure(ctx: ReportContext, comparisons: list[Comparison]) -> None:
    # each main arm in its algorithm's colour ('MADPO σ=2' as MADPO)
    colors = {c.main: figures.colors_for([c.main.split(" ")[0]])[c.main.split(" ")[0]] for c in comparisons}
    panels = [
        figures.PairedPanel(
            c.title,
            [t.task for t in c.tasks],
            [t.differences for t in c.tasks],
            list(c.paired),
            c.overall_paired,
            _across(c),
            colors[c.main],
        )
        for c in comparisons
    ]
    fig = figures.paired_figure(
        panels, f"A − X, {ctx.normalizer.short_label}", "Per-seed differences of final score (A − X)"
    )
    ctx.save_figure(
        fig,
        FIGURE,
        "Paired per-seed differences",
        f"Per pair of arms and task: each seed's final-score difference A − X ({ctx.normalizer.label}) as a "
        f"point, and their mean with its 95% bootstrap CI over paired seeds ({ctx.reps.aggregate} reps) as "
        "a diamond; last, the mean of the per-task mean differences with its CI stratified by task; "
        f"dashed: zero. Tasks with fewer than {MIN_PAIRS} pairs have points only. Numbers: {TABLE}.csv.",
    )


def _in_words(ctx: ReportContext, c: Comparison) -> str:
    if c.overall_paired is None:
        return (
            f"{c.title}: {c.pairs} pairs, no task with {MIN_PAIRS} or more: no paired interval and no "
            "detectable difference to report"
        )
    est, iqm = c.overall_paired, c.overall_iqm
    pairs = sum(len(t.seeds) for t in c.included)
    unpaired = sum(t.runs for t in c.tasks) - 2 * pairs
    return (
        f"{c.title}: paired difference {_signed(est)} over {pairs} pairs on {count_tasks(len(c.included))}"
        + (f" ({unpaired} runs unpaired)" if unpaired else "")
        + f"; from this spread the study could detect an IQM difference of {_mde(iqm):.3f} (paired: "
        f"{_mde(est):.3f}) in {ctx.normalizer.short_label} at {POWER:.0%} power, two-sided {ALPHA:.0%} test"
    )


def _signed(est: stats.Estimate) -> str:
    """'+0.030 [-0.020, +0.080]': an estimate whose sign is the point."""
    return f"{float(est.point):+.3f} [{float(est.low):+.3f}, {float(est.high):+.3f}]"
