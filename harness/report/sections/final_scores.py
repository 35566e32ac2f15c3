"""The final-score section: each arm's final return per task (raw), then over the tasks every plain arm
finished, the aggregates (IQM, mean, median, optimality gap), the probability of improvement of the
--main arms over the --baselines, and performance profiles, all on normalised scores."""

from __future__ import annotations

import numpy as np
import pandas as pd

from harness.report import figures, stats, tables
from harness.report.context import DEFAULT_MAIN, FINAL, ReportContext
from harness.report.curves import Curve
from harness.report.labels import ordered_tasks
from harness.report.sections.estimates import arm_lines, final_matrix, finished_finals


def final_scores(ctx: ReportContext) -> None:
    lines = arm_lines(ctx)
    tasks_all = ordered_tasks({c.run.scenario for c in ctx.main})
    finals, early_all = {}, []
    for label, by_task in lines.items():
        scores, early = final_matrix(ctx, by_task, tasks_all)
        finals[label] = scores
        early_all += early
    # Aggregate over the tasks where every plain arm (an algorithm without overrides; every arm when
    # there is none) that covers the most tasks has a finished run. An arm on fewer tasks (a lambda or
    # sigma study beside the main grid, the released preset on one robot of three) is left out of the
    # aggregates rather than shrinking the comparison to its tasks.
    plain = {ctx.arm(c.run) for c in ctx.plain} & set(finals) or set(finals)
    covered = {
        k: {t for j, t in enumerate(tasks_all) if np.isfinite(m[:, j]).any()} for k, m in finals.items()
    }
    widest = max((len(covered[k]) for k in plain), default=0)
    tasks = [t for t in tasks_all if all(t in covered[k] for k in plain if len(covered[k]) == widest)]
    partial = sorted((k for k in finals if not set(tasks) <= covered[k]), key=figures.label_order)
    if tasks and partial:
        ctx.warn(
            f"left out of the final aggregates for lack of finished runs on every one of their tasks "
            f"({', '.join(tasks)}): {', '.join(partial)}"
        )
        finals = {k: v for k, v in finals.items() if k not in partial}
    dropped = [t for t in tasks_all if t not in tasks]
    if early_all:
        ctx.warn(
            f"{len(early_all)} runs did not reach their scenario's final step and are left out of final "
            f"scores: {'; '.join(early_all)}"
        )
    _per_task_table(ctx, lines, tasks_all)
    _per_run_table(ctx, lines, tasks_all)
    if not tasks:
        ctx.warn("no scenario has a finished run of every algorithm: no final aggregates")
        return
    index = [tasks_all.index(t) for t in tasks]
    finals = {k: v[:, index] for k, v in finals.items()}
    ctx.aggregate_tasks = list(tasks)
    scope = f"{len(tasks)} tasks ({', '.join(tasks)})" + (
        f"; left out for lack of finished runs of some plain arm: {', '.join(dropped)}" if dropped else ""
    )
    how = (
        f"Final score of a run: {FINAL[ctx.metric]}, as "
        f"{ctx.normalizer.label}; runs that stopped early are left out (listed in the warnings). Over "
        f"{scope}. "
    )
    _aggregates(ctx, finals, how)
    _improvement(ctx, finals, how)
    _profiles(ctx, finals, how)


def _per_task_table(ctx: ReportContext, lines: dict[str, dict[str, list[Curve]]], tasks: list[str]) -> None:
    rows = []
    for task in tasks:
        row = {"task": task}
        for label in sorted(lines, key=figures.label_order):
            curves = lines[label].get(task, [])
            done = finished_finals(ctx, curves)
            if done.size == 0:
                row[label] = "n/a" if not curves else f"n/a (0/{len(curves)} finished)"
                continue
            est = stats.interval_estimate(done[:, None], stats.mean, ctx.reps.aggregate, ctx.options.seed)
            row[label] = tables.CI(est.point[()], est.low[()], est.high[()], n=int(done.size), digits=1)
        rows.append(row)
    ctx.save_table(
        tables.Table(
            "table_final_returns",
            "Final return per task",
            f"Mean final score (raw; {FINAL[ctx.metric]}) over each arm's finished runs, "
            f"95% bootstrap CI over runs ({ctx.reps.aggregate} reps), n = runs.",
            pd.DataFrame(rows),
        )
    )


def _per_run_table(ctx: ReportContext, lines: dict[str, dict[str, list[Curve]]], tasks: list[str]) -> None:
    """Every run's final score, raw and normalised, so a result can be checked run by run (and pairs of
    arms matched by seed outside the report)."""
    rows = []
    for label in sorted(lines, key=figures.label_order):
        for task in tasks:
            for curve in lines[label].get(task, []):
                final = ctx.final(curve)
                normalised = (
                    float(ctx.normalizer(task, np.array([final]))[0]) if np.isfinite(final) else np.nan
                )
                rows.append(
                    {
                        "arm": label,
                        "task": task,
                        "seed": curve.run.seed,
                        "cell": curve.run.cell,
                        "finished": bool(np.isfinite(final)),
                        "final score": round(final, 3) if np.isfinite(final) else np.nan,
                        "normalised": round(normalised, 5) if np.isfinite(normalised) else np.nan,
                    }
                )
    ctx.save_table(
        tables.Table(
            "table_run_scores",
            "Final score of every run",
            f"Each run's final score ({FINAL[ctx.metric]}), raw and as {ctx.normalizer.label}; a run that "
            "stopped early has none.",
            pd.DataFrame(rows),
        )
    )


def _aggregates(ctx: ReportContext, finals: dict[str, np.ndarray], how: str) -> None:
    estimates = {
        k: stats.interval_estimate(v, stats.aggregates, ctx.reps.aggregate, ctx.options.seed)
        for k, v in finals.items()
    }
    names = list(stats.AGGREGATE_NAMES)
    fig = figures.interval_figure(estimates, names, ctx.normalizer.short_label, "Final-score aggregates")
    how_ci = how + f"95% stratified-bootstrap CIs, {ctx.reps.aggregate} reps."
    ctx.save_figure(
        fig, "fig_aggregates", "Final-score aggregates (IQM, mean, median, optimality gap)", how_ci
    )
    rows = [
        {
            "algorithm": k,
            "runs": int(np.isfinite(finals[k]).sum()),
            **{n: tables.CI(e.point[i], e.low[i], e.high[i]) for i, n in enumerate(names)},
        }
        for k, e in sorted(estimates.items(), key=lambda kv: figures.label_order(kv[0]))
    ]
    ctx.save_table(tables.Table("table_aggregates", "Final-score aggregates", how_ci, pd.DataFrame(rows)))


def _improvement(ctx: ReportContext, finals: dict[str, np.ndarray], how: str) -> None:
    pairs = _improvement_pairs(ctx, list(finals))
    ctx.compared = pairs
    if not pairs:
        return
    estimates = {
        f"{arm} > {other}": stats.paired_interval_estimate(
            finals[arm],
            finals[other],
            stats.probability_of_improvement,
            ctx.reps.improvement,
            ctx.options.seed,
        )
        for arm, other in pairs
    }
    how_ci = how + (
        "P(A > X): the probability that a run of arm A scores above a run of arm X (Mann-Whitney), per "
        "task, averaged over tasks; 95% stratified-bootstrap CIs "
        f"(independent resampling of both, {ctx.reps.improvement} reps)."
    )
    fig = figures.interval_figure(
        estimates, ["P(A > X)"], "probability of improvement", "Probability of improvement of A over X"
    )
    ctx.save_figure(fig, "fig_improvement", "Probability of improvement", how_ci)
    rows = [
        {"A": arm, "X": other, "P(A > X)": tables.CI(e.point[0], e.low[0], e.high[0])}
        for (arm, other), e in zip(pairs, estimates.values(), strict=True)
    ]
    ctx.save_table(
        tables.Table("table_improvement", "Probability of improvement", how_ci, pd.DataFrame(rows))
    )


def _improvement_pairs(ctx: ReportContext, arms: list[str]) -> list[tuple[str, str]]:
    """(A, X) for every arm A that --main names and every arm X that --baselines names (default: every
    arm that is not an A). A name matches an arm by its label ("MADPO σ=30") or its algorithm (madpo)."""
    algorithm = {ctx.arm(c.run): c.run.algorithm.lower() for c in ctx.main}

    def named(names: list[str], flag: str, asked: bool = True) -> list[str]:
        wanted = {n.lower() for n in names}
        found = [a for a in arms if a.lower() in wanted or algorithm.get(a) in wanted]
        if not found and asked:  # the default arm missing (a sweep without MADPO) is not worth a warning
            ctx.warn(
                f"probability of improvement: {flag} {', '.join(names)} matches no arm (arms: "
                f"{', '.join(arms)}); skipped"
            )
        return found

    main = named(ctx.options.main or DEFAULT_MAIN, "--main", asked=bool(ctx.options.main))
    if not main:
        return []
    others = [a for a in arms if a not in main]
    baselines = named(ctx.options.baselines, "--baselines") if ctx.options.baselines else others
    pairs = [(a, x) for a in main for x in baselines if x != a]
    if not pairs:
        ctx.warn("probability of improvement needs a main arm and a baseline: skipped")
    return pairs


def _profiles(ctx: ReportContext, finals: dict[str, np.ndarray], how: str) -> None:
    values = np.concatenate([v[np.isfinite(v)] for v in finals.values()])
    taus = np.linspace(min(0.0, values.min()), max(1.0, values.max()), 81)
    profiles = {
        k: stats.interval_estimate(v, stats.score_distribution(taus), ctx.reps.profile, ctx.options.seed)
        for k, v in finals.items()
    }
    fig = figures.profile_figure(taus, profiles, ctx.normalizer.short_label, "Performance profiles")
    ctx.save_figure(
        fig,
        "fig_profiles",
        "Performance profiles (score distributions)",
        how + f"Share of runs (all tasks) scoring above tau, 95% stratified-bootstrap bands "
        f"({ctx.reps.profile} reps), as rliable's create_performance_profile.",
    )
