"""Build reports/<name>/ from the runs of one or more sweeps: figures, tables and index.md.

Which studies appear is decided from the data: the main comparison uses the runs with no
algorithm overrides; a study of one MADPO setting (incentive, lambda, sigma, update order) appears
when some MADPO runs override that setting and at least two values are present (runs with the
default count as the default value).
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from harness.report import EXPORT_FORMATS, figures, stats, tables
from harness.report.incentive import incentive_section
from harness.report.load import (
    METRICS,
    REFERENCE_SWEEP,
    Curve,
    ReportData,
    ReportDataError,
    RunRecord,
    align,
    final_score,
    load_sweeps,
    reference_curves,
    return_curves,
    step_grid,
)
from harness.report.marl_eval import FILE_NAME as MARL_EVAL_FILE
from harness.report.marl_eval import MarlEvalError, write_marl_eval
from harness.report.normalize import (
    MODES,
    REFERENCE_FILE,
    NormalizationError,
    Normalizer,
    minmax_normalizer,
    reference_normalizer,
)
from harness.sweep import MAX_NAME_LENGTH, NAME_RE
from madpo import metrics
from madpo.envs.catalog import MAMUJOCO_SCENARIOS

GRID_POINTS = 101  # points of the common step grid every curve is interpolated onto
FINAL_WINDOW = 0.1  # metric train: a run's final score is its mean return over the last 10 % of the steps
# What each metric's returns are, for captions: every figure and table says which it shows.
RETURNS = {
    "eval": "Deterministic evaluation return (each agent's mean action on environment copies of their own, "
    "eval.episodes episodes every eval.interval iterations and after the last)",
    "train": "Training episode return (the sampling policies' episodes)",
}
FINAL = {
    "eval": "its last evaluation's mean return",
    "train": f"its mean training return over the last {FINAL_WINDOW:.0%} of the scenario's steps",
}
PAPER_STEPS = 10_000_000  # Table 5 extrapolates to the paper's MA-MuJoCo budget
PAPER_STEPS_LABEL = "1e7"
MIN_RUNS = 5  # rliable's advice and the paper's seed count: fewer runs per cell gets a warning
BASELINE = "HAPPO"
DEXHANDS_PREFIX = "MuJoCo-ShadowHand"
PANEL_GROUPS = (("Ant", "Ant-"), ("HalfCheetah", "HalfCheetah-"), ("Walker2d", "Walker2d-"))
STUDIES = {
    "algo.incentive": ("fig5_incentive", "Incentive ablation (paper Fig. 5)", "incentive"),
    "algo.lam": ("fig6_lambda", "Sensitivity to lambda (paper Fig. 6/10)", "lambda"),
    "algo.sigma": ("fig6_sigma", "Sensitivity to sigma (paper Fig. 6/10)", "sigma"),
    "algo.order": ("fig9_order", "Update order (paper Fig. 9)", "update order"),
}


class ReportError(ValueError):
    """The report cannot be built from this input; the message is one line."""


@dataclass
class ReportOptions:
    sweeps: list[str]
    name: str | None = None
    iqm: bool = False
    export: str | None = None
    strict: bool = False
    reps: int | None = None  # None: rliable's recommended sizes per estimate kind (stats.py)
    seed: int = 0
    normalize: str = "reference"
    metric: str = "eval"  # eval: deterministic evaluation returns; train: training episode returns
    results_dir: Path = Path("results")
    reports_dir: Path = Path("reports")
    reference_file: Path = REFERENCE_FILE
    # another code base's curves drawn beside the runs: ("HARL HAPPO", docs/validation/harl_reference.csv)
    references: list[tuple[str, Path]] = field(default_factory=list)
    # what the probability of improvement compares: arms named by label or algorithm (default: MADPO's
    # arms against every other arm)
    main: list[str] = field(default_factory=lambda: ["madpo"])
    baselines: list[str] = field(default_factory=list)


@dataclass
class ReportResult:
    directory: Path
    figures: list[str] = field(default_factory=list)
    tables: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    left_out: list[str] = field(default_factory=list)
    seconds: float = 0.0
    contents: dict[str, dict[str, list]] = field(default_factory=dict)  # figure stem -> figures.describe()


@dataclass
class _Reps:
    curve: int
    aggregate: int
    improvement: int
    profile: int

    @classmethod
    def of(cls, reps: int | None) -> _Reps:
        if reps is None:
            return cls(stats.CURVE_REPS, stats.AGGREGATE_REPS, stats.IMPROVEMENT_REPS, stats.PROFILE_REPS)
        return cls(reps, reps, reps, reps)

    def describe(self) -> str:
        return (
            f"{self.aggregate} for aggregate metrics, {self.improvement} for probability of improvement, "
            f"{self.profile} for performance profiles, {self.curve} per step point of each curve"
        )


def _tasks(n: int) -> str:
    return f"{n} task" if n == 1 else f"{n} tasks"


def label_of(algorithm: str) -> str:
    return algorithm.upper()


# How an arm's label names the overrides that set it apart: the paper's symbols where it has them.
OVERRIDE_NAMES = {"algo.sigma": "σ", "algo.lam": "λ"}


def arm_label(run: RunRecord) -> str:
    """'HAPPO', or the algorithm and the overrides that set the run apart: 'MADPO σ=30'."""
    extra = ", ".join(
        f"{OVERRIDE_NAMES.get(k, k.removeprefix('algo.'))}={_fmt_value(v)}"
        for k, v in sorted(run.variant_overrides.items())
    )
    return f"{label_of(run.algorithm)} {extra}" if extra else label_of(run.algorithm)


def _steps_label(steps: int) -> str:
    """5e5, 1e6, 2.5e5: the paper's way of writing a budget."""
    exponent = len(str(int(steps))) - 1
    return f"{steps / 10**exponent:g}e{exponent}"


def _fmt_value(value: object) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


class _Builder:
    def __init__(self, options: ReportOptions, data: ReportData, out: Path) -> None:
        self.o = options
        self.data = data
        self.out = out
        self.reps = _Reps.of(options.reps)
        self.result = ReportResult(
            directory=out,
            missing=list(data.missing),
            problems=list(data.problems),
            left_out=list(data.left_out),
        )
        self.sections: list[str] = []
        self.coverage: list[pd.DataFrame] = []
        self.metric = options.metric
        self.curves = return_curves(data, self.metric)
        algorithms = {label_of(r.algorithm) for r in data.runs}
        for label, path in options.references:
            if label_of(label) in algorithms:
                raise ReportError(
                    f"--reference {label!r}: the sweeps have an algorithm of that name; give the reference "
                    f"a label of its own (e.g. 'HARL {label}')"
                )
            try:
                self.curves.update({c.run.key: c for c in reference_curves(label, path, self.metric)})
            except ReportDataError as exc:
                raise ReportError(str(exc)) from None
        if not self.curves and self.metric == "eval":
            raise ReportError(
                f"no evaluation returns in sweeps {', '.join(self._sweeps())} (runs logged before "
                "evaluation existed, run with eval.interval=0, or not evaluated yet); --metric train "
                "reports their training returns"
            )
        if not self.curves:
            raise ReportError(
                f"no return curves in sweeps {', '.join(self._sweeps())} (no run logged an episode return "
                "yet)"
            )
        without = [r.key for r in data.runs if r.has_log and r.key not in self.curves]
        if without:
            why = "no evaluation yet" if self.metric == "eval" else "no finished episode yet"
            self.result.warnings.append(
                f"{len(without)} runs have {why}, so no return curve (their throughput still counts in "
                f"Table 5): {'; '.join(without)}"
            )
        self.normalizer = self._normalizer()
        self.end_step = self._end_steps()
        budgets: dict[str, set[int]] = {}
        for r in data.runs:
            if r.budget_steps:
                budgets.setdefault(r.scenario, set()).add(r.budget_steps)
        # runs of one scenario with different budgets (sweeps at 5e5 and 1e6, say) are arms of their own
        self.mixed_budgets = any(len(b) > 1 for b in budgets.values())
        self._clip_references()
        # Every arm (algorithm plus the overrides that set its runs apart) is a line of the main figures;
        # the runs without overrides are each algorithm's plain arm (the studies' HAPPO reference).
        self.main = list(self.curves.values())
        self.plain = [c for c in self.main if not c.run.variant_overrides]

    # ------------------------------------------------------------ set-up

    def _sweeps(self) -> list[str]:
        return sorted({r.sweep for r in self.data.runs})

    def _normalizer(self) -> Normalizer:
        scenarios = sorted({c.run.scenario for c in self.curves.values()})
        try:
            if self.o.normalize == "minmax":
                values = {
                    s: np.concatenate([c.values for c in self.curves.values() if c.run.scenario == s])
                    for s in scenarios
                }
                return minmax_normalizer(values)
            return reference_normalizer(scenarios, self.o.reference_file)
        except NormalizationError as exc:
            raise ReportError(str(exc)) from None

    def _end_steps(self) -> dict[str, float]:
        """Per scenario, the step a finished run reaches: its budget, else the furthest any run got.

        From the sweeps' own runs: a reference curve (--reference) that ran longer must not make every
        run of the sweeps look unfinished; it is scored where they end."""
        ends: dict[str, float] = {}
        own = [c for c in self.curves.values() if c.run.sweep != REFERENCE_SWEEP]
        for curve in own or self.curves.values():
            s = curve.run.scenario
            end = float(curve.run.budget_steps) if curve.run.budget_steps else curve.logged_to
            ends[s] = max(ends.get(s, 0.0), end)
        return ends

    def arm(self, run: RunRecord) -> str:
        """The run's arm label; with its budget when the report holds runs of different budgets, so the
        budgets are kept apart ('HAPPO (5e5 steps)') instead of one looking unfinished beside the other."""
        label = arm_label(run)
        if self.mixed_budgets and run.budget_steps and run.sweep != REFERENCE_SWEEP:
            label += f" ({_steps_label(run.budget_steps)} steps)"
        return label

    def _end_of(self, curve: Curve) -> float:
        """Where a run is finished: its own budget, else (a reference; a log without one) its scenario's."""
        own = curve.run.budget_steps if curve.run.sweep != REFERENCE_SWEEP else None
        return float(own) if own else self.end_step[curve.run.scenario]

    def final(self, curve: Curve) -> float:
        """A run's final score (NaN when it stopped early), at its own budget's end."""
        return final_score(curve, self._end_of(curve), FINAL_WINDOW)

    def _clip_references(self) -> None:
        """A reference curve that ran past the sweeps' end is compared where they end: cut it there."""
        for key, curve in list(self.curves.items()):
            end = self.end_step.get(curve.run.scenario)
            if curve.run.sweep != REFERENCE_SWEEP or end is None or curve.logged_to <= end:
                continue
            inside = curve.steps <= end
            if not inside.any():
                del self.curves[key]
                continue
            self.curves[key] = dataclasses.replace(
                curve, steps=curve.steps[inside], values=curve.values[inside], logged_to=end
            )

    def _by_label(
        self, curves: list[Curve], label: Callable[[Curve], str]
    ) -> dict[str, dict[str, list[Curve]]]:
        out: dict[str, dict[str, list[Curve]]] = {}
        for c in sorted(curves, key=lambda c: (c.run.scenario, c.run.seed, c.run.cell)):
            out.setdefault(label(c), {}).setdefault(c.run.scenario, []).append(c)
        return out

    # ------------------------------------------------------------ estimates

    def _matrix(self, by_task: dict[str, list[Curve]], tasks: list[str], grid: np.ndarray, normalised: bool):
        width = max(len(by_task.get(t, [])) for t in tasks)
        out = np.full((width, len(tasks), len(grid)), np.nan)
        for j, task in enumerate(tasks):
            curves = by_task.get(task, [])
            if not curves:
                continue
            aligned = align(curves, grid)
            out[: len(curves), j] = self.normalizer(task, aligned) if normalised else aligned
        return out

    def _final_matrix(
        self, by_task: dict[str, list[Curve]], tasks: list[str]
    ) -> tuple[np.ndarray, list[str]]:
        width = max(len(by_task.get(t, [])) for t in tasks)
        out = np.full((width, len(tasks)), np.nan)
        early = []
        for j, task in enumerate(tasks):
            for i, curve in enumerate(by_task.get(task, [])):
                score = self.final(curve)
                if np.isnan(score):
                    early.append(
                        f"{curve.run.key} stopped at step {curve.logged_to:.0f} of {self._end_of(curve):.0f}"
                    )
                out[i, j] = self.normalizer(task, np.array([score]))[0]
        return out, early

    def _curve_panel(
        self,
        title: str,
        figure: str,
        lines: dict[str, dict[str, list[Curve]]],
        tasks: list[str],
        normalised: bool,
        statistic: stats.Statistic,
    ) -> figures.CurvePanel | None:
        curves = [c for by_task in lines.values() for t in tasks for c in by_task.get(t, [])]
        if not curves:
            return None
        grid = step_grid(curves, GRID_POINTS)
        estimates, counts = {}, {}
        for label, by_task in lines.items():
            present = [t for t in tasks if by_task.get(t)]
            if not present:
                continue
            scores = self._matrix(by_task, present, grid, normalised)
            estimates[label] = stats.interval_estimate(scores, statistic, self.reps.curve, self.o.seed)
            reaching = np.sum(~np.isnan(scores), axis=(0, 1))
            counts[label] = (sum(len(by_task[t]) for t in present), int(reaching[-1]))
            self.coverage.append(
                pd.DataFrame(
                    {"figure": figure, "panel": title, "line": label, "step": grid, "runs": reaching}
                )
            )
        if len(set(counts.values())) == 1:
            total, last = next(iter(counts.values()))
            note = f"{total} runs per line, {last} at the last step"
        else:
            note = "\n".join(
                f"{k}: {n} runs, {m} at the last step"
                for k, (n, m) in sorted(counts.items(), key=lambda kv: figures.label_order(kv[0]))
            )
        return figures.CurvePanel(title, grid, estimates, note=note)

    # ------------------------------------------------------------ sections

    def _save_figure(self, fig, stem: str, title: str, how: str) -> None:
        self.result.contents[stem] = figures.describe(fig)
        names = figures.save(fig, stem, self.out)
        self.result.figures.extend(names)
        self.sections.append(f"### {title}\n\n![{title}]({stem}.png)\n\n{how} [PDF]({stem}.pdf)\n")

    def _save_table(self, table: tables.Table) -> None:
        names = tables.write(table, self.out)
        self.result.tables.extend(names)
        links = ", ".join(f"[{n.rsplit('.', 1)[1]}]({n})" for n in names)
        self.sections.append(
            f"### {table.title}\n\n{table.caption} ({links})\n\n{tables.to_markdown(table.frame)}"
        )

    def per_task_curves(self) -> None:
        lines = self._by_label(self.main, lambda c: self.arm(c.run))
        tasks = _ordered_tasks({c.run.scenario for c in self.main})
        panels = [
            p
            for t in tasks
            if (p := self._curve_panel(t, "fig2_task_curves", lines, [t], False, stats.mean)) is not None
        ]
        if not panels:
            return
        kind = "evaluation return" if self.metric == "eval" else "training episode return"
        fig = figures.curve_figure(panels, kind, f"{kind.capitalize()} per task, mean over runs with 95% CI")
        self._save_figure(
            fig,
            "fig2_task_curves",
            "Per-task return curves (paper Fig. 2 and 7)",
            f"{RETURNS[self.metric]}, raw (not normalised), of the runs without overrides, interpolated on a "
            f"{GRID_POINTS}-point step grid inside each run's own range (never extrapolated); line: mean "
            "over "
            f"runs, band: 95% stratified-bootstrap CI ({self.reps.curve} reps per point). Runs reaching each "
            "point: coverage_curves.csv.",
        )

    def iqm_curves(self) -> None:
        lines = self._by_label(self.main, lambda c: self.arm(c.run))
        present = {c.run.scenario for c in self.main}
        groups = [
            (
                f"All MA-MuJoCo ({_tasks(len([t for t in MAMUJOCO_SCENARIOS if t in present]))})",
                [t for t in MAMUJOCO_SCENARIOS if t in present],
            )
        ]
        for name, prefix in PANEL_GROUPS:
            groups.append(
                (
                    f"{name} ({_tasks(len([t for t in present if t.startswith(prefix)]))})",
                    [t for t in MAMUJOCO_SCENARIOS if t in present and t.startswith(prefix)],
                )
            )
        dex = sorted(t for t in present if t.startswith(DEXHANDS_PREFIX))
        groups.append((f"Bi-DexHands MuJoCo ports ({_tasks(len(dex))})", dex))
        panels = [
            p
            for title, tasks in groups
            if tasks
            if (p := self._curve_panel(title, "fig4_iqm", lines, tasks, True, stats.iqm)) is not None
        ]
        if not panels:
            return
        fig = figures.curve_figure(
            panels, self.normalizer.short_label, "IQM of normalised return across tasks"
        )
        self._save_figure(
            fig,
            "fig4_iqm",
            "IQM of normalised return against environment steps (paper Fig. 4)",
            f"{RETURNS[self.metric]}: IQM over all runs and tasks of the panel of the "
            f"{self.normalizer.label}, per step of a "
            f"{GRID_POINTS}-point grid (runs interpolated inside their own range only); band: 95% stratified-"
            f"bootstrap CI (rliable's resampling, {self.reps.curve} reps per point). Runs reaching each "
            "point: "
            "coverage_curves.csv.",
        )

    def final_scores(self) -> None:
        lines = self._by_label(self.main, lambda c: self.arm(c.run))
        tasks_all = _ordered_tasks({c.run.scenario for c in self.main})
        finals, early_all = {}, []
        for label, by_task in lines.items():
            scores, early = self._final_matrix(by_task, tasks_all)
            finals[label] = scores
            early_all += early
        # Aggregate over the tasks where every plain arm (an algorithm without overrides; every arm when
        # there is none) has a finished run. An arm run on fewer tasks (a lambda or sigma study beside the
        # main grid) is left out of the aggregates rather than shrinking the comparison to its tasks.
        plain = {self.arm(c.run) for c in self.plain} & set(finals) or set(finals)
        covered = {
            k: {t for j, t in enumerate(tasks_all) if np.isfinite(m[:, j]).any()} for k, m in finals.items()
        }
        tasks = [t for t in tasks_all if all(t in covered[k] for k in plain)]
        partial = sorted((k for k in finals if not set(tasks) <= covered[k]), key=figures.label_order)
        if tasks and partial:
            self.result.warnings.append(
                f"left out of the final aggregates for lack of finished runs on every one of their tasks "
                f"({', '.join(tasks)}): {', '.join(partial)}"
            )
            finals = {k: v for k, v in finals.items() if k not in partial}
        dropped = [t for t in tasks_all if t not in tasks]
        if early_all:
            self.result.warnings.append(
                f"{len(early_all)} runs did not reach their scenario's final step and are left out of final "
                f"scores: {'; '.join(early_all)}"
            )
        self._per_task_table(lines, tasks_all)
        if not tasks:
            self.result.warnings.append(
                "no scenario has a finished run of every algorithm: no final aggregates"
            )
            return
        index = [tasks_all.index(t) for t in tasks]
        finals = {k: v[:, index] for k, v in finals.items()}
        scope = f"{len(tasks)} tasks ({', '.join(tasks)})" + (
            f"; left out for lack of finished runs of some plain arm: {', '.join(dropped)}" if dropped else ""
        )
        how = (
            f"Final score of a run: {FINAL[self.metric]}, as "
            f"{self.normalizer.label}; runs that stopped early are left out (listed in the warnings). Over "
            f"{scope}. "
        )
        self._aggregates(finals, how)
        self._improvement(finals, how)
        self._profiles(finals, how)
        self.final_scores_by_label = finals
        self.final_tasks = tasks

    def _per_task_table(self, lines: dict[str, dict[str, list[Curve]]], tasks: list[str]) -> None:
        rows = []
        for task in tasks:
            row = {"task": task}
            for label in sorted(lines, key=figures.label_order):
                curves = lines[label].get(task, [])
                scores = np.array([self.final(c) for c in curves])
                done = scores[np.isfinite(scores)]
                if done.size == 0:
                    row[label] = "n/a" if not curves else f"n/a (0/{len(curves)} finished)"
                    continue
                est = stats.interval_estimate(done[:, None], stats.mean, self.reps.aggregate, self.o.seed)
                row[label] = tables.CI(est.point[()], est.low[()], est.high[()], n=int(done.size), digits=1)
            rows.append(row)
        self._save_table(
            tables.Table(
                "table_final_returns",
                "Final return per task",
                f"Mean final score (raw; {FINAL[self.metric]}) over the finished runs without overrides, "
                f"95% bootstrap CI over runs ({self.reps.aggregate} reps), n = runs.",
                pd.DataFrame(rows),
            )
        )

    def _aggregates(self, finals: dict[str, np.ndarray], how: str) -> None:
        estimates = {
            k: stats.interval_estimate(v, stats.aggregates, self.reps.aggregate, self.o.seed)
            for k, v in finals.items()
        }
        names = list(stats.AGGREGATE_NAMES)
        fig = figures.interval_figure(estimates, names, self.normalizer.short_label, "Final-score aggregates")
        how_ci = how + f"95% stratified-bootstrap CIs, {self.reps.aggregate} reps."
        self._save_figure(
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
        self._save_table(
            tables.Table("table_aggregates", "Final-score aggregates", how_ci, pd.DataFrame(rows))
        )

    def _improvement(self, finals: dict[str, np.ndarray], how: str) -> None:
        pairs = self._improvement_pairs(list(finals))
        if not pairs:
            return
        estimates = {
            f"{arm} > {other}": stats.paired_interval_estimate(
                finals[arm],
                finals[other],
                stats.probability_of_improvement,
                self.reps.improvement,
                self.o.seed,
            )
            for arm, other in pairs
        }
        how_ci = how + (
            "P(A > X): the probability that a run of arm A scores above a run of arm X (Mann-Whitney), per "
            "task, averaged over tasks; 95% stratified-bootstrap CIs "
            f"(independent resampling of both, {self.reps.improvement} reps)."
        )
        fig = figures.interval_figure(
            estimates, ["P(A > X)"], "probability of improvement", "Probability of improvement of A over X"
        )
        self._save_figure(fig, "fig_improvement", "Probability of improvement", how_ci)
        rows = [
            {"A": arm, "X": other, "P(A > X)": tables.CI(e.point[0], e.low[0], e.high[0])}
            for (arm, other), e in zip(pairs, estimates.values(), strict=True)
        ]
        self._save_table(
            tables.Table("table_improvement", "Probability of improvement", how_ci, pd.DataFrame(rows))
        )

    def _improvement_pairs(self, arms: list[str]) -> list[tuple[str, str]]:
        """(A, X) for every arm A that --main names and every arm X that --baselines names (default: every
        arm that is not an A). A name matches an arm by its label ("MADPO σ=30") or its algorithm (madpo)."""
        algorithm = {self.arm(c.run): c.run.algorithm.lower() for c in self.main}

        def named(names: list[str], flag: str) -> list[str]:
            wanted = {n.lower() for n in names}
            found = [a for a in arms if a.lower() in wanted or algorithm.get(a) in wanted]
            if not found:
                self.result.warnings.append(
                    f"probability of improvement: {flag} {', '.join(names)} matches no arm (arms: "
                    f"{', '.join(arms)}); skipped"
                )
            return found

        main = named(self.o.main, "--main")
        if not main:
            return []
        others = [a for a in arms if a not in main]
        baselines = named(self.o.baselines, "--baselines") if self.o.baselines else others
        pairs = [(a, x) for a in main for x in baselines if x != a]
        if not pairs:
            self.result.warnings.append("probability of improvement needs a main arm and a baseline: skipped")
        return pairs

    def _profiles(self, finals: dict[str, np.ndarray], how: str) -> None:
        values = np.concatenate([v[np.isfinite(v)] for v in finals.values()])
        taus = np.linspace(min(0.0, values.min()), max(1.0, values.max()), 81)
        profiles = {
            k: stats.interval_estimate(v, stats.score_distribution(taus), self.reps.profile, self.o.seed)
            for k, v in finals.items()
        }
        fig = figures.profile_figure(taus, profiles, self.normalizer.short_label, "Performance profiles")
        self._save_figure(
            fig,
            "fig_profiles",
            "Performance profiles (score distributions)",
            how + f"Share of runs (all tasks) scoring above tau, 95% stratified-bootstrap bands "
            f"({self.reps.profile} reps), as rliable's create_performance_profile.",
        )

    def studies(self) -> None:
        madpo = [c for c in self.curves.values() if c.run.algorithm.lower() == "madpo"]
        for key, (stem, title, name) in STUDIES.items():
            candidates = [c for c in madpo if set(c.run.variant_overrides) <= {key}]
            if not any(key in c.run.variant_overrides for c in candidates):
                continue
            groups: dict[str, list[Curve]] = {}
            for c in candidates:
                value = c.run.variant_overrides.get(key, c.run.params.get(key))
                groups.setdefault(_fmt_value(value), []).append(c)
            if len(groups) < 2:
                continue
            self._study(key, stem, title, name, groups)

    def _study(self, key: str, stem: str, title: str, name: str, groups: dict[str, list[Curve]]) -> None:
        values = sorted(groups, key=_value_order)
        by_value = {v: {} for v in values}
        for v in values:
            for c in groups[v]:
                by_value[v].setdefault(c.run.scenario, []).append(c)
        tasks = [
            t
            for t in _ordered_tasks({c.run.scenario for v in values for c in groups[v]})
            if all(t in by_value[v] for v in values)
        ]
        if not tasks:
            self.result.warnings.append(f"{title}: no scenario has runs of every {name} value; skipped")
            return
        estimates, rows = {}, []
        for v in values:
            scores, early = self._final_matrix(by_value[v], tasks)
            if not np.isfinite(scores).any():
                continue
            est = stats.interval_estimate(scores, stats.iqm, self.reps.aggregate, self.o.seed)
            estimates[v] = est
            rows.append(
                {
                    name: v,
                    "runs": int(np.isfinite(scores).sum()),
                    "runs stopped early": len(early),
                    "final IQM": tables.CI(est.point[()], est.low[()], est.high[()]),
                }
            )
        reference = None
        happo = self._by_label(self.plain, lambda c: label_of(c.run.algorithm)).get(BASELINE, {})
        if happo and all(t in happo for t in tasks):
            scores, _ = self._final_matrix(happo, tasks)
            if np.isfinite(scores).any():
                est = stats.interval_estimate(scores, stats.iqm, self.reps.aggregate, self.o.seed)
                reference = (BASELINE, est)
                rows.append(
                    {
                        name: f"{BASELINE} (reference)",
                        "runs": int(np.isfinite(scores).sum()),
                        "runs stopped early": 0,
                        "final IQM": tables.CI(est.point[()], est.low[()], est.high[()]),
                    }
                )
        how = (
            f"MADPO runs differing only in {key} over {len(tasks)} tasks ({', '.join(tasks)}); final IQM of "
            "the "
            f"{self.normalizer.label} over the last {FINAL_WINDOW:.0%} of steps, 95% stratified-bootstrap "
            "CIs "
            f"({self.reps.aggregate} reps)"
            + ("; dashed line: HAPPO's final IQM on the same tasks." if reference else ".")
        )
        if estimates:
            point = [estimates[v] for v in values if v in estimates]
            shown = [v for v in values if v in estimates]
            one = {
                v: stats.Estimate(e.point.reshape(1), e.low.reshape(1), e.high.reshape(1), e.reps)
                for v, e in zip(shown, point, strict=True)
            }
            ref1 = (
                None
                if reference is None
                else (
                    reference[0],
                    stats.Estimate(
                        reference[1].point.reshape(1),
                        reference[1].low.reshape(1),
                        reference[1].high.reshape(1),
                        reference[1].reps,
                    ),
                )
            )
            fig = figures.sensitivity_figure(
                shown,
                list(one.values()),
                name,
                "final IQM, " + self.normalizer.short_label,
                title,
                reference=ref1,
            )
            self._save_figure(fig, f"{stem}_final", f"{title}: final IQM", how)
        lines = {f"MADPO {name}={v}": by_value[v] for v in values}
        panel = self._curve_panel(f"IQM over {_tasks(len(tasks))}", stem, lines, tasks, True, stats.iqm)
        if panel is not None:
            fig = figures.curve_figure([panel], self.normalizer.short_label, f"{title}: IQM across tasks")
            self._save_figure(
                fig,
                f"{stem}_curves",
                f"{title}: IQM curves",
                f"IQM across the same tasks per step, 95% CIs ({self.reps.curve} reps per point).",
            )
        self._save_table(tables.Table(stem, title, how, pd.DataFrame(rows)))

    def wall_time(self) -> None:
        tidy = self.data.tidy
        sps = tidy[tidy["metric"] == metrics.STEPS_PER_S]
        # Every run counts, per arm, whether or not an episode has ended yet.
        arm_of = {r.key: self.arm(r) for r in self.data.runs}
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
                    {
                        "task": scenario,
                        "algorithm": arm,
                        "runs": len(per_run),
                        "sps": float(np.mean(per_run)),
                    }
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
            "per "
            "wall "
            "second; a run's rate is its env steps over the summed iteration times (steps / steps_per_s of "
            "each "
            "iteration record: rollout and update, not start-up or resume), averaged over runs. Measured on "
            "this "
            "report's machines with however many runs shared them, so ratios to HAPPO are the comparable "
            "numbers."
        )
        algos = sorted(frame["algorithm"].unique(), key=figures.label_order)
        wide = []
        for task in _ordered_tasks(set(frame["task"])):
            row = {"task": task, "training steps": f"{PAPER_STEPS_LABEL}"}
            for a in algos:
                hit = frame[(frame["task"] == task) & (frame["algorithm"] == a)]
                row[a] = (
                    f"{tables.fmt_duration(hit['seconds'].iloc[0])} ({hit['time vs HAPPO'].iloc[0]:.2f}x)"
                    if not hit.empty
                    else "-"
                )
            wide.append(row)
        self._save_table(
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
        self._save_table(tables.Table("table5_throughput", "Throughput per algorithm and task", how, long))

    def coverage_tables(self) -> None:
        rows = []
        runs = [r for r in self.data.runs]
        cells: dict[tuple[str, str, str], list] = {}
        for r in runs:
            cells.setdefault(
                (label_of(r.algorithm), r.scenario, r.overrides_json if r.variant_overrides else ""), []
            ).append(r)
        for (label, scenario, overrides), members in sorted(cells.items()):
            with_curve = [self.curves[r.key] for r in members if r.key in self.curves]
            finished = [c for c in with_curve if np.isfinite(self.final(c))]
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
                        f"{min(c.logged_to for c in with_curve):.0f}-"
                        f"{max(c.logged_to for c in with_curve):.0f}"
                    )
                    if with_curve
                    else "-",
                }
            )
            if len(members) < MIN_RUNS:
                self.result.warnings.append(
                    f"{label} on {scenario}{' ' + overrides if overrides else ''}: {len(members)} runs, "
                    "fewer than "
                    f"{MIN_RUNS}; its confidence intervals are unreliable"
                )
        self._save_table(
            tables.Table(
                "table_runs",
                "Runs per cell",
                "Every run found, by algorithm, task and overrides: runs with logged returns, runs that "
                "reached the "
                "final step, logs recovered from damage or truncation, and the range of last steps.",
                pd.DataFrame(rows),
            )
        )
        if self.coverage:
            pd.concat(self.coverage, ignore_index=True).to_csv(self.out / "coverage_curves.csv", index=False)


def _ordered_tasks(tasks: set[str]) -> list[str]:
    known = [t for t in MAMUJOCO_SCENARIOS if t in tasks]
    return known + sorted(t for t in tasks if t not in known)


def _value_order(value: str) -> tuple[int, float, str]:
    try:
        return (0, float(value), value)
    except ValueError:
        return (1, 0.0, value)


REPORT_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]*$")  # sweep names joined by '+'


def _check(options: ReportOptions) -> None:
    if options.normalize not in MODES:
        raise ReportError(f"--normalize {options.normalize!r}: must be one of {', '.join(MODES)}")
    if options.metric not in METRICS:
        raise ReportError(f"--metric {options.metric!r}: must be one of {', '.join(METRICS)}")
    if options.export is not None and options.export not in EXPORT_FORMATS:
        raise ReportError(f"--export {options.export!r}: must be one of {', '.join(EXPORT_FORMATS)}")
    if options.reps is not None and options.reps < 1:
        raise ReportError(f"--reps {options.reps}: must be a positive integer")
    if options.name is not None and (not REPORT_NAME_RE.match(options.name) or len(options.name) > 200):
        raise ReportError(f"--name {options.name!r}: must be a plain directory name (letters, digits, . _ -)")
    for sweep in options.sweeps:
        # a sweep is a directory directly under --results-dir: '../x' or '/x' would read elsewhere
        if not NAME_RE.match(sweep) or len(sweep) > MAX_NAME_LENGTH:
            raise ReportError(
                f"sweep {sweep!r}: not a sweep name; give the name of a directory directly under "
                f"--results-dir ({options.results_dir})"
            )


def build_report(options: ReportOptions, echo: Callable[[str], None] = lambda _: None) -> ReportResult:
    """Read the sweeps, compute every study the data allows, and write reports/<name>/ in one piece.

    The report is built in a temporary directory beside the target and moved into place at the end, so
    a failure leaves an earlier report of the same name untouched."""
    started = time.perf_counter()
    _check(options)
    try:
        data = load_sweeps(options.results_dir, options.sweeps)
    except ReportDataError as exc:
        raise ReportError(str(exc)) from None
    echo(f"read {len(data.runs)} runs ({len(data.tidy)} tidy rows) in {time.perf_counter() - started:.1f} s")
    if options.strict and data.missing:
        raise ReportError(
            f"--strict: {len(data.missing)} cells have no complete result, e.g. {data.missing[0]}"
        )
    sweeps = sorted({r.sweep for r in data.runs}) or options.sweeps
    name = options.name or "+".join(sweeps)
    target = Path(options.reports_dir) / name
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f".{name}.", dir=target.parent))
        # mkdtemp makes it 0700; a report is for colleagues, so give it the mode mkdir would
        os.chmod(work, 0o777 & ~_umask())
    except OSError as exc:
        raise ReportError(
            f"{exc.filename or target.parent}: cannot write the report ({exc.strerror}); "
            "choose a writable --reports-dir"
        ) from None
    try:
        builder = _Builder(options, data, work)
        builder.per_task_curves()
        if options.iqm:
            builder.iqm_curves()
        builder.final_scores()
        builder.studies()
        incentive_section(data, builder._save_figure, builder._save_table, builder.result.warnings.append)
        builder.wall_time()
        builder.coverage_tables()
        result = builder.result
        if options.export == "marl-eval":
            try:
                write_marl_eval(work / MARL_EVAL_FILE, builder.curves.values(), builder.arm, builder.final)
            except MarlEvalError as exc:
                raise ReportError(str(exc)) from None
        elif options.export:
            export = work / f"tidy.{options.export}"
            if options.export == "csv":
                data.tidy.to_csv(export, index=False)
            else:
                data.tidy.to_parquet(export, index=False)
        result.seconds = time.perf_counter() - started
        _write_index(work, options, data, builder, name)
        if target.exists():
            old = target.with_name(f".{name}.old")
            shutil.rmtree(old, ignore_errors=True)
            target.rename(old)
            work.rename(target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            work.rename(target)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    result.directory = target
    return result


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _write_index(out: Path, options: ReportOptions, data: ReportData, builder: _Builder, name: str) -> None:
    result = builder.result
    per_cell: dict[tuple[str, str, str], int] = {}
    for r in data.runs:
        key = (r.algorithm, r.scenario, r.overrides_json if r.variant_overrides else "")
        per_cell[key] = per_cell.get(key, 0) + 1
    counts = sorted(per_cell.values())
    lines = [
        f"# Report: {name}",
        "",
        f"- Sweeps: {', '.join(sorted({r.sweep for r in data.runs}))} (results dir `{options.results_dir}`)",
        f"- Runs: {len(data.runs)} in {len(per_cell)} cells (algorithm x task x overrides); runs per cell: "
        + (f"{counts[0]}-{counts[-1]}" if counts else "0"),
        f"- Normalisation: {builder.normalizer.label}",
        "- Bootstrap: stratified over runs within each task (rliable's resampling), 95% percentile "
        "intervals, "
        f"seed {options.seed}; reps: {builder.reps.describe()}",
        f"- Returns: {RETURNS[options.metric]} (`--metric {options.metric}`)",
        f"- Step grid: {GRID_POINTS} points, runs interpolated only inside their own step range; final "
        f"score: {FINAL[options.metric]}",
        f"- Built in {result.seconds:.1f} s by `madpo report`",
        "",
    ]
    for title, items in (
        ("Warnings", result.warnings),
        ("Missing or unfinished cells", result.missing),
        ("Recovered logs (damaged or unfinished; their complete part is used)", result.problems),
        ("Runs left out", data.left_out),
    ):
        if items:
            lines += [f"## {title}", ""] + [f"- {item}" for item in items] + [""]
    lines += ["## Figures and tables", ""] + builder.sections
    if options.export:
        lines += [f"Tidy table: [tidy.{options.export}](tidy.{options.export})", ""]
    (out / "index.md").write_text("\n".join(lines))
