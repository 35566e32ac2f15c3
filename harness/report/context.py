"""What every section of a report shares: the options, the loaded runs and their return curves, how scores
are normalised, where each run is finished, and the output (directory, index sections, warnings).

ReportContext is built once per report from the loaded sweeps; the section modules (harness/report/sections/)
read it and write their figures and tables through it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from harness import slices
from harness.report import figures, stats, tables
from harness.report.curves import FINAL_WINDOW, Curve, final_score, return_curves
from harness.report.labels import label_of, steps_label, variant_label
from harness.report.normalize import (
    REFERENCE_FILE,
    NormalizationError,
    Normalizer,
    minmax_normalizer,
    reference_normalizer,
)
from harness.report.references import REFERENCE_SWEEP, reference_curves
from harness.report.runs import ReportData, ReportDataError, RunRecord

GRID_POINTS = 101  # points of the common step grid every curve is interpolated onto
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
BASELINE = "HAPPO"  # what the studies and the wall-time table compare against
DEFAULT_MAIN = ["madpo"]  # the arms the probability of improvement is computed for unless --main says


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
    reference_scores: Path | None = None  # the user's file, read on top of reference_file
    # another code base's curves drawn beside the runs: ("HARL HAPPO", docs/validation/harl_reference.csv)
    references: list[tuple[str, Path]] = field(default_factory=list)
    # what the probability of improvement compares: arms named by label or algorithm (empty: MADPO's arms,
    # DEFAULT_MAIN, against every other arm, and no word when the report has none)
    main: list[str] = field(default_factory=list)
    baselines: list[str] = field(default_factory=list)
    # --only KEY=VALUES (harness.slices): report only these cells of the sweeps, e.g. a study's finished part
    only: list[str] = field(default_factory=list)


@dataclass
class ReportResult:
    directory: Path
    figures: list[str] = field(default_factory=list)
    tables: list[str] = field(default_factory=list)
    files: list[str] = field(default_factory=list)  # the other files: data beside the figures, exports
    warnings: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    left_out: list[str] = field(default_factory=list)
    seconds: float = 0.0
    contents: dict[str, dict[str, list]] = field(default_factory=dict)  # figure stem -> figures.describe()


@dataclass
class Reps:
    """Bootstrap repetitions per kind of estimate."""

    curve: int
    aggregate: int
    improvement: int
    profile: int

    @classmethod
    def of(cls, reps: int | None) -> Reps:
        if reps is None:
            return cls(stats.CURVE_REPS, stats.AGGREGATE_REPS, stats.IMPROVEMENT_REPS, stats.PROFILE_REPS)
        return cls(reps, reps, reps, reps)

    def describe(self) -> str:
        return (
            f"{self.aggregate} for aggregate metrics, {self.improvement} for probability of improvement, "
            f"{self.profile} for performance profiles, {self.curve} per step point of each curve"
        )


class ReportContext:
    """One report's inputs and outputs. Raises ReportError when the runs have no return curve to report."""

    def __init__(self, options: ReportOptions, data: ReportData, out: Path) -> None:
        self.options = options
        self.data = data
        self.out = out
        self.metric = options.metric
        self.reps = Reps.of(options.reps)
        self.result = ReportResult(
            directory=out,
            missing=list(data.missing),
            problems=list(data.problems),
            left_out=list(data.left_out),
        )
        self.sections: list[str] = []  # index.md's entries, one per figure or table, in the order written
        self.files: list[str] = []  # index.md's entries for the other files (save_file)
        self.summary: list[str] = []  # index.md's lines in plain words, above its figures and tables
        self.coverage: list[pd.DataFrame] = []  # runs reaching each step of each curve panel's lines
        self.curves = self._curves()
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
        # What the final-score section compared, for the sections after it: the tasks of the final
        # aggregates, and the (--main arm, baseline arm) pairs of the probability of improvement.
        self.aggregate_tasks: list[str] = []
        self.compared: list[tuple[str, str]] = []

    # ------------------------------------------------------------ set-up

    def _curves(self) -> dict[str, Curve]:
        """run key -> return curve: the sweeps' runs, and the --reference curves beside them."""
        curves = return_curves(self.data, self.metric)
        algorithms = {label_of(r.algorithm) for r in self.data.runs}
        for label, path in self.options.references:
            if label_of(label) in algorithms:
                raise ReportError(
                    f"--reference {label!r}: the sweeps have an algorithm of that name; give the reference "
                    f"a label of its own (e.g. 'HARL {label}')"
                )
            try:
                found = reference_curves(label, path, self.metric)
            except ReportDataError as exc:
                raise ReportError(str(exc)) from None
            # a slice (--only) holds the reference to its scenarios and seeds; algo and grid name the sweeps'
            wanted = {k: v for k, v in slices.parse(self.options.only).items() if k in ("env", "seed")}
            curves.update({c.run.key: c for c in found if slices.matches(_reference_value(c), wanted)})
        sweeps = sorted({r.sweep for r in self.data.runs})
        if not curves and self.metric == "eval":
            raise ReportError(
                f"no evaluation returns in sweeps {', '.join(sweeps)} (runs logged before "
                "evaluation existed, run with eval.interval=0, or not evaluated yet); --metric train "
                "reports their training returns"
            )
        if not curves:
            raise ReportError(
                f"no return curves in sweeps {', '.join(sweeps)} (no run logged an episode return yet)"
            )
        without = [r.key for r in self.data.runs if r.has_log and r.key not in curves]
        if without:
            why = "no evaluation yet" if self.metric == "eval" else "no finished episode yet"
            self.warn(
                f"{len(without)} runs have {why}, so no return curve (their throughput still counts in "
                f"Table 5): {'; '.join(without)}"
            )
        return curves

    def _normalizer(self) -> Normalizer:
        scenarios = sorted({c.run.scenario for c in self.curves.values()})
        try:
            if self.options.normalize == "minmax":
                values = {
                    s: np.concatenate([c.values for c in self.curves.values() if c.run.scenario == s])
                    for s in scenarios
                }
                return minmax_normalizer(values)
            return reference_normalizer(scenarios, self.options.reference_file, self.options.reference_scores)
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

    # ------------------------------------------------------------ runs

    def arm(self, run: RunRecord) -> str:
        """The run's arm label; with its budget when the report holds runs of different budgets, so the
        budgets are kept apart ('HAPPO (5e5 steps)') instead of one looking unfinished beside the other."""
        variant = self.variant(run)
        return f"{label_of(run.algorithm)} {variant}" if variant else label_of(run.algorithm)

    def variant(self, run: RunRecord) -> str:
        """What sets the run's arm apart from its algorithm's plain one, as the arm label says it: 'σ=30',
        '(5e5 steps)', 'σ=30 (5e5 steps)', or '' for none."""
        parts = [variant_label(run)]
        if self.mixed_budgets and run.budget_steps and run.sweep != REFERENCE_SWEEP:
            parts.append(f"({steps_label(run.budget_steps)} steps)")
        return " ".join(p for p in parts if p)

    def end_of(self, curve: Curve) -> float:
        """Where a run is finished: its own budget, else (a reference; a log without one) its scenario's."""
        own = curve.run.budget_steps if curve.run.sweep != REFERENCE_SWEEP else None
        return float(own) if own else self.end_step[curve.run.scenario]

    def final(self, curve: Curve) -> float:
        """A run's final score (NaN when it stopped early), at its own budget's end."""
        return final_score(curve, self.end_of(curve), FINAL_WINDOW)

    # ------------------------------------------------------------ output

    def warn(self, message: str) -> None:
        self.result.warnings.append(message)

    def save_figure(self, fig: Figure, stem: str, title: str, how: str) -> None:
        """Write <stem>.png and .pdf and their index entry; `how` is the caption saying what it shows."""
        self.result.contents[stem] = figures.describe(fig)
        names = figures.save(fig, stem, self.out)
        self.result.figures.extend(names)
        self.sections.append(f"### {title}\n\n![{title}]({stem}.png)\n\n{how} [PDF]({stem}.pdf)\n")

    def save_file(self, name: str, what: str) -> None:
        """Name a file written into the report beside its figures and tables, in index.md and the output."""
        self.result.files.append(name)
        self.files.append(f"- [{name}]({name}): {what}")

    def save_table(self, table: tables.Table) -> None:
        names = tables.write(table, self.out)
        self.result.tables.extend(names)
        links = ", ".join(f"[{n.rsplit('.', 1)[1]}]({n})" for n in names)
        self.sections.append(
            f"### {table.title}\n\n{table.caption} ({links})\n\n{tables.to_markdown(table.frame)}"
        )


def _reference_value(curve: Curve) -> Callable[[str], object]:
    """A reference curve's value of a slice key (env and seed; it has no algo or grid of the sweeps')."""
    return lambda key: {"env": curve.run.scenario, "seed": curve.run.seed}.get(key)
