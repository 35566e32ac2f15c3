"""Curves: each run's log records as rows of one tidy table, its return curve, the common step grid, and
its final score.

The tidy table has one row per (run, record, metric): sweep, cell, algorithm, scenario, seed,
overrides (JSON, keys sorted), topic, iteration, step, wall_time, metric, value. Iteration-topic
fields keep their names (madpo/metrics.py); episode-topic fields are prefixed "episode/".

A run's final score is defined here once (`final_score`, with FINAL_WINDOW) for every part of the report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from madpo import metrics
from madpo.sink import TOPIC_ITERATION

if TYPE_CHECKING:  # runs.py builds the tidy table with this module's functions
    from harness.report.runs import ReportData, RunRecord

RETURN_METRIC = "episode/" + metrics.RETURN
EVAL_METRIC = metrics.EVAL_RETURN  # the eval topic's fields already carry its name: "eval/return"
METRICS = ("eval", "train")  # what a report's returns are: deterministic evaluations, or training episodes
FINAL_WINDOW = 0.1  # metric train: a run's final score is its mean return over the last 10 % of the steps
_CATEGORICAL = frozenset({"sweep", "cell", "algorithm", "scenario", "overrides", "topic", "metric"})
TIDY_COLUMNS = (
    "sweep",
    "cell",
    "algorithm",
    "scenario",
    "seed",
    "overrides",
    "topic",
    "iteration",
    "step",
    "wall_time",
    "metric",
    "value",
)


@dataclass
class LogRows:
    """One run's tidy rows as columns (identity columns are added once, for all runs, by load_sweeps)."""

    topic: np.ndarray  # object
    iteration: np.ndarray
    step: np.ndarray
    wall_time: np.ndarray
    metric: np.ndarray  # object
    value: np.ndarray

    def __len__(self) -> int:
        return len(self.value)


def _column(recs: list[dict[str, Any]], key: str) -> np.ndarray | None:
    """A record field as float64 (None -> NaN); None when the field is not numeric (e.g. a string)."""
    values = [r.get(key) for r in recs]
    if any(isinstance(v, str) for v in values):
        return None
    try:
        return np.array(values, dtype=np.float64)
    except (TypeError, ValueError):
        return None


def log_rows(records: dict[str, list[dict[str, Any]]]) -> LogRows | None:
    """A log's records (topic -> records) as tidy rows: every numeric field of every record that has an
    iteration and a step; None when there is none."""
    wall_by_iteration: dict[Any, Any] = {}
    for rec in records.get(TOPIC_ITERATION, []):
        wall_by_iteration[rec.get(metrics.ITERATION)] = rec.get(metrics.WALL_TIME)
    parts: list[LogRows] = []
    for topic, recs in records.items():
        recs = [
            r for r in recs if r.get(metrics.ITERATION) is not None and r.get(metrics.ENV_STEPS) is not None
        ]
        if not recs:
            continue
        fields: dict[str, None] = {}
        for rec in recs:
            fields.update(dict.fromkeys(rec))
        names, columns = [], []
        for key in fields:
            if key in (metrics.ITERATION, metrics.ENV_STEPS):
                continue
            column = _column(recs, key)
            if column is not None:
                plain = topic == TOPIC_ITERATION or key.startswith(f"{topic}/")
                names.append(key if plain else f"{topic}/{key}")
                columns.append(column)
        if not columns:
            continue
        n, m = len(recs), len(columns)
        iteration = np.array([r[metrics.ITERATION] for r in recs], dtype=np.int64)
        wall = np.array([wall_by_iteration.get(r[metrics.ITERATION]) for r in recs], dtype=np.float64)
        parts.append(
            LogRows(
                topic=np.full(n * m, topic, dtype=object),
                iteration=np.tile(iteration, m),
                step=np.tile(np.array([r[metrics.ENV_STEPS] for r in recs], dtype=np.float64), m),
                wall_time=np.tile(wall, m),
                metric=np.repeat(np.array(names, dtype=object), n),
                value=np.concatenate(columns),
            )
        )
    if not parts:
        return None
    return LogRows(*(np.concatenate([getattr(p, f) for p in parts]) for f in LogRows.__dataclass_fields__))


def tidy_frame(runs: list[RunRecord], rows: list[LogRows]) -> pd.DataFrame:
    """The tidy table of all runs: identity columns from per-run codes, so no string is copied per row."""
    if not rows:
        return pd.DataFrame(
            {c: pd.Series(dtype="category" if c in _CATEGORICAL else float) for c in TIDY_COLUMNS}
        )
    sizes = np.array([len(r) for r in rows])
    run_index = np.repeat(np.arange(len(rows)), sizes)

    def per_run(values: list[Any]) -> pd.Categorical:
        categories = list(dict.fromkeys(values))
        codes = np.array([categories.index(v) for v in values])
        return pd.Categorical.from_codes(codes[run_index], categories=categories)

    columns: dict[str, Any] = {
        "sweep": per_run([r.sweep for r in runs]),
        "cell": per_run([r.cell for r in runs]),
        "algorithm": per_run([r.algorithm for r in runs]),
        "scenario": per_run([r.scenario for r in runs]),
        "seed": np.array([r.seed for r in runs], dtype=np.int64)[run_index],
        "overrides": per_run([r.overrides_json for r in runs]),
        "topic": pd.Categorical(np.concatenate([r.topic for r in rows])),
        "iteration": np.concatenate([r.iteration for r in rows]),
        "step": np.concatenate([r.step for r in rows]),
        "wall_time": np.concatenate([r.wall_time for r in rows]),
        "metric": pd.Categorical(np.concatenate([r.metric for r in rows])),
        "value": np.concatenate([r.value for r in rows]),
    }
    return pd.DataFrame(columns)[list(TIDY_COLUMNS)]


@dataclass
class Curve:
    """One run's return against env steps: its evaluations' mean returns (metric "eval"), or the mean of
    the training episodes that finished at each step ("train")."""

    run: RunRecord
    steps: np.ndarray
    values: np.ndarray
    logged_to: float  # the furthest env step the run logged anything at (episodes end more rarely)
    metric: str = "train"
    # metric "eval": the step of the run's last evaluation when its return was not finite (NaN, inf); the
    # curve ends at the last finite one, and the run has no final score (final_score)
    not_finite_at: float | None = None

    @property
    def last_step(self) -> float:
        return float(self.steps[-1])


def return_curves(data: ReportData, metric: str = "eval") -> dict[str, Curve]:
    """run key -> its return curve. metric "eval": the deterministic evaluations (eval topic); "train":
    the training episodes (iteration-record means when a run has no episode records)."""
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {', '.join(METRICS)}, got {metric!r}")
    tidy = data.tidy
    curves: dict[str, Curve] = {}
    if tidy.empty:
        return curves
    by_key = {(run.sweep, run.cell): run for run in data.runs}
    logged_to = tidy.groupby(["sweep", "cell"], observed=True)["step"].max().to_dict()
    names = [EVAL_METRIC] if metric == "eval" else [RETURN_METRIC, metrics.EPISODE_RETURN]
    wanted = tidy[tidy["metric"].isin(names)]
    finite = np.isfinite(wanted["value"].to_numpy(dtype=float))
    last_evaluation: dict[tuple[str, str], float] = {}
    if metric == "eval" and not finite.all():
        # where a run's last evaluation has no finite return, its last finite one is not its final score
        last_step = wanted.groupby(["sweep", "cell"], observed=True)["step"].max().to_dict()
        bad = wanted[~finite]
        for sweep, cell, step in zip(bad["sweep"], bad["cell"], bad["step"], strict=True):
            if step == last_step[(sweep, cell)]:
                last_evaluation[(sweep, cell)] = float(step)
    wanted = wanted[finite]
    for (sweep, cell, name), rows in wanted.groupby(["sweep", "cell", "metric"], observed=True, sort=False):
        run = by_key[(sweep, cell)]
        if name == metrics.EPISODE_RETURN and run.key in curves:
            continue  # episode records win
        means = rows.groupby("step", sort=True)["value"].mean()
        steps = means.index.to_numpy(dtype=float)
        end = max(float(logged_to[(sweep, cell)]), float(steps[-1]))
        curve = Curve(run, steps, means.to_numpy(dtype=float), end, metric)
        at = last_evaluation.get((sweep, cell))
        if at is not None and at > curve.last_step:  # no finite return at that step at all
            curve.not_finite_at = at
        curves[run.key] = curve
    return curves


def step_grid(curves: list[Curve], points: int) -> np.ndarray:
    """Evenly spaced steps from the earliest to the latest step any of `curves` reached."""
    first = min(float(c.steps[0]) for c in curves)
    last = max(c.last_step for c in curves)
    return np.linspace(first, last, points) if last > first else np.array([first])


def align(curves: list[Curve], grid: np.ndarray) -> np.ndarray:
    """[len(curves), len(grid)]: each curve interpolated inside its own step range, NaN outside it.

    A run's range ends where it stopped logging: training episodes end more rarely than iterations, so
    after its last episode a run keeps that episode's return up to its last logged step (and a run that
    trained to the end reaches the grid's end, not a step short of it).
    """
    out = np.full((len(curves), len(grid)), np.nan)
    for i, curve in enumerate(curves):
        inside = (grid >= curve.steps[0]) & (grid <= max(curve.last_step, curve.logged_to))
        out[i, inside] = np.interp(grid[inside], curve.steps, curve.values)  # held after the last point
    return out


def final_score(
    curve: Curve, end_step: float, window: float = FINAL_WINDOW, tolerance: float = 0.01
) -> float:
    """A run's final score: its last evaluation (metric "eval"), or the mean return of the training
    episodes that ended in the last `window` share of [0, end_step] (the last episode's when none did);
    NaN when the run stopped logging more than `tolerance` of end_step early, and when its last evaluation
    is not finite (an earlier evaluation does not stand in for it; the report warns, naming the run)."""
    if curve.logged_to < end_step * (1.0 - tolerance):
        return math.nan
    if curve.metric == "eval":
        return math.nan if curve.not_finite_at is not None else float(curve.values[-1])
    inside = curve.steps >= end_step * (1.0 - window)
    return float(np.mean(curve.values[inside])) if inside.any() else float(curve.values[-1])
