"""Read every run of one or more sweeps into one tidy table, and align runs on a common step grid.

The tidy table has one row per (run, record, metric): sweep, cell, algorithm, scenario, seed,
overrides (JSON, keys sorted), topic, iteration, step, wall_time, metric, value. Iteration-topic
fields keep their names (madpo/metrics.py); episode-topic fields are prefixed "episode/".

A run's identity comes from its state.json, else from the log's "cell" metadata, else from the
resolved config. Damaged or truncated logs contribute what `read_run` recovers, and the problem is
kept (`RunRecord.problem`) so the report can say so.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from harness.report.studies import STUDY_KEYS
from harness.runstate import CONFIG_FILE, LOG_FILE, STATE_FILE, cell_dirs, read_grid
from madpo import metrics
from madpo.sink import TOPIC_ITERATION

# Override keys that name the cell rather than change the algorithm.
IDENTITY_KEYS = frozenset({"algo", "env", "seed", "budget"})
RETURN_METRIC = "episode/" + metrics.RETURN
EVAL_METRIC = metrics.EVAL_RETURN  # the eval topic's fields already carry its name: "eval/return"
METRICS = ("eval", "train")  # what a report's returns are: deterministic evaluations, or training episodes
PARALLEL_MIN_CELLS = 16  # cells per worker process below which reading stays in-process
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


class ReportDataError(ValueError):
    """Input the report cannot use (missing sweep, unreadable state); the message is one line."""


@dataclass
class RunRecord:
    """One run (cell) as found on disk."""

    sweep: str
    cell: str
    cell_dir: Path
    algorithm: str
    scenario: str
    seed: int
    overrides: dict[str, Any]
    status: str  # from state.json; "unknown" without one
    has_log: bool
    log_complete: bool
    problem: str | None  # what was damaged in the log and what was recovered
    params: dict[str, Any] = field(default_factory=dict)  # STUDY_KEYS values from the resolved config
    budget_steps: int | None = None
    shared: frozenset[str] = frozenset()  # override keys every run of the report sets to the same value

    @property
    def key(self) -> str:
        """Unique across sweeps (a cell id is a config hash, so two sweeps can share one)."""
        return f"{self.sweep}/{self.cell}"

    @property
    def overrides_json(self) -> str:
        return json.dumps(self.overrides, sort_keys=True, default=str)

    @property
    def variant_overrides(self) -> dict[str, Any]:
        """Overrides that set this run apart: not the cell's identity, nor settings every run shares, nor
        its budget (budget.*: the report keeps budgets apart by the steps they end at)."""
        return {
            k: v
            for k, v in self.overrides.items()
            if k not in IDENTITY_KEYS and not k.startswith("budget.") and k not in self.shared
        }


@dataclass
class ReportData:
    runs: list[RunRecord]
    tidy: pd.DataFrame
    missing: list[str]  # one line per cell that has no usable result, and why
    problems: list[str]  # one line per recovered (damaged or unfinished) log
    left_out: list[str] = field(default_factory=list)  # runs on disk deliberately not used, and why


# ---------------------------------------------------------------- discovery


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ReportDataError(f"{path}: not readable JSON ({' '.join(str(exc).split())})") from None
    if not isinstance(data, dict):
        raise ReportDataError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def _overrides(value: Any) -> dict[str, Any]:
    if value is None:
        return {}
    if isinstance(value, str):
        value = json.loads(value) if value.strip() else {}
    if isinstance(value, list):  # Hydra strings "key=value"
        value = dict(item.split("=", 1) for item in value if "=" in item)
    if not isinstance(value, dict):
        raise ValueError(f"overrides must be a mapping, got {type(value).__name__}")
    return {str(k).lstrip("+~"): v for k, v in value.items()}


def _config_values(config: dict[str, Any]) -> tuple[dict[str, Any], int | None]:
    params = {}
    for key in STUDY_KEYS:
        node: Any = config
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if node is not None:
            params[key] = node
    budget = (config.get("budget") or {}).get("total_steps") if isinstance(config, dict) else None
    return params, budget if isinstance(budget, int) else None


def find_sweeps(results_dir: Path) -> list[str]:
    if not results_dir.is_dir():
        raise ReportDataError(f"results directory {results_dir} does not exist")
    return sorted(p.name for p in results_dir.iterdir() if p.is_dir() and not p.name.startswith("."))


def _load_config(cell_dir: Path, metadata: dict[str, dict[str, str]]) -> dict[str, Any]:
    text = None
    if (cell_dir / CONFIG_FILE).exists():
        text = (cell_dir / CONFIG_FILE).read_text()
    elif "config" in metadata and "yaml" in metadata["config"]:
        text = metadata["config"]["yaml"]
    if text is None:
        return {}
    try:
        config = yaml.safe_load(text)
    except yaml.YAMLError:
        return {}
    return config if isinstance(config, dict) else {}


def _identity(
    cell_dir: Path, state: dict[str, Any], metadata: dict[str, dict[str, str]], config: dict[str, Any]
) -> tuple[str, str, int, dict[str, Any]]:
    cell_meta = metadata.get("cell", {})
    algo = state.get("algo") or cell_meta.get("algo") or (config.get("algo") or {}).get("name")
    env = state.get("env") or cell_meta.get("env") or (config.get("env") or {}).get("name")
    seed = state.get("seed", cell_meta.get("seed", config.get("seed")))
    raw_overrides = state.get("overrides", cell_meta.get("overrides"))
    if not algo or not env or seed is None:
        raise ReportDataError(
            f"{cell_dir}: cannot tell the run's algorithm, scenario and seed (no state.json, cell metadata "
            "or config)"
        )
    try:
        seed = int(seed)
        overrides = _overrides(raw_overrides)
    except (TypeError, ValueError) as exc:
        raise ReportDataError(f"{cell_dir}: bad seed or overrides in its state ({exc})") from None
    return str(algo), str(env), seed, overrides


@dataclass
class _Rows:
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


def _tidy_rows(records: dict[str, list[dict[str, Any]]]) -> _Rows | None:
    wall_by_iteration: dict[Any, Any] = {}
    for rec in records.get(TOPIC_ITERATION, []):
        wall_by_iteration[rec.get(metrics.ITERATION)] = rec.get(metrics.WALL_TIME)
    parts: list[_Rows] = []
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
            _Rows(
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
    return _Rows(*(np.concatenate([getattr(p, f) for p in parts]) for f in _Rows.__dataclass_fields__))


def _tidy_frame(runs: list[RunRecord], rows: list[_Rows]) -> pd.DataFrame:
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


def _load_cell(sweep: str, cell_dir: Path) -> tuple[RunRecord, _Rows | None]:
    from harness.runlog import RunLogError, read_run

    state = _read_json(cell_dir / STATE_FILE) if (cell_dir / STATE_FILE).exists() else {}
    log_path = cell_dir / LOG_FILE
    records: dict[str, list[dict[str, Any]]] = {}
    metadata: dict[str, dict[str, str]] = {}
    complete, problem, has_log = False, None, log_path.exists()
    if has_log:
        try:
            log = read_run(log_path)
        except RunLogError as exc:
            has_log, problem = False, str(exc)
        else:
            records, metadata, complete, problem = log.records, log.metadata, log.complete, log.problem
    config = _load_config(cell_dir, metadata)
    algo, env, seed, overrides = _identity(cell_dir, state, metadata, config)
    params, budget = _config_values(config)
    run = RunRecord(
        sweep=sweep,
        cell=str(state.get("cell_id") or cell_dir.name),
        cell_dir=cell_dir,
        algorithm=algo,
        scenario=env,
        seed=seed,
        overrides=overrides,
        status=str(state.get("status", "unknown")),
        has_log=has_log,
        log_complete=complete,
        problem=problem,
        params=params,
        budget_steps=budget,
    )
    return run, _tidy_rows(records) if has_log else None


def _shared_overrides(runs: list[RunRecord]) -> frozenset[str]:
    """Keys every run overrides to one same value (e.g. a sweep-wide train.n_envs): not a variant."""
    if not runs:
        return frozenset()
    first = runs[0].overrides
    return frozenset(
        k for k, v in first.items() if all(k in r.overrides and r.overrides[k] == v for r in runs[1:])
    )


def _load_cells(cells: list[tuple[str, Path]]) -> list[tuple[RunRecord, _Rows | None]]:
    # Decoding logs is CPU-bound Python: spread big reports over the cores, keep small ones in-process.
    workers = min(len(cells) // PARALLEL_MIN_CELLS, os.cpu_count() or 1, 8)
    if workers < 2:
        return [_load_cell(sweep, cell_dir) for sweep, cell_dir in cells]
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
            return list(pool.map(_load_cell, *zip(*cells, strict=True), chunksize=8))
    except (OSError, BrokenProcessPool):  # no processes to be had here: read in this one
        return [_load_cell(sweep, cell_dir) for sweep, cell_dir in cells]


def load_sweeps(results_dir: Path, sweeps: list[str]) -> ReportData:
    """Read every cell of `sweeps` under `results_dir` (all sweeps there when `sweeps` is empty)."""
    results_dir = Path(results_dir)
    names = sweeps or find_sweeps(results_dir)
    if not names:
        raise ReportDataError(f"no sweeps under {results_dir}")
    cells: list[tuple[str, Path]] = []
    missing: list[str] = []
    skipped: list[str] = []
    for sweep in names:
        sweep_dir = results_dir / sweep
        if not sweep_dir.is_dir():
            known = ", ".join(find_sweeps(results_dir)) if results_dir.is_dir() else "none"
            raise ReportDataError(f"sweep {sweep!r} not found in {results_dir} (sweeps there: {known})")
        found = cell_dirs(sweep_dir, with_log_only=True)
        grid = read_grid(sweep_dir)
        on_disk = {p.name for p in found}
        missing += [
            f"{sweep}/{cell}: in the sweep's grid, never started"
            for cell in grid or []
            if cell not in on_disk
        ]
        if grid is not None:
            # Cells of an earlier expansion (e.g. another --budget) would mix two experiments: leave them out.
            stale = sorted(on_disk - set(grid))
            if stale:
                skipped.append(
                    f"{sweep}: {len(stale)} cells on disk are not in the sweep's last expansion (grid.json) "
                    "and are "
                    f"left out: {', '.join(stale)}"
                )
            found = [p for p in found if p.name in set(grid)]
        if not found and not grid:
            missing.append(f"{sweep}: no cells on disk")
        cells += [(sweep, cell_dir) for cell_dir in found]
    runs: list[RunRecord] = []
    rows: list[_Rows] = []
    with_rows: list[RunRecord] = []
    problems: list[str] = []
    seen: dict[str, str] = {}
    for run, tidy in _load_cells(cells):
        if run.cell in seen:
            # A cell id is a hash of the resolved config: the same run, met again in another sweep.
            skipped.append(f"{run.key}: the same cell as {seen[run.cell]}/{run.cell}; counted once")
            continue
        seen[run.cell] = run.sweep
        runs.append(run)
        name = f"{run.key} ({run.algorithm}, {run.scenario}, seed {run.seed})"
        if run.problem:
            problems.append(f"{run.key}: {run.problem}")
        if tidy is None or len(tidy) == 0:
            why = run.problem or ("no log" if not run.has_log else "log has no metric records")
            missing.append(f"{name}: status {run.status}, {why}")
            continue
        if run.status not in ("done", "unknown"):
            missing.append(f"{name}: status {run.status}; its partial log is used")
        rows.append(tidy)
        with_rows.append(run)
    shared = _shared_overrides(runs)
    for run in runs:
        run.shared = shared
    tidy = _tidy_frame(with_rows, rows)
    return ReportData(runs=runs, tidy=tidy, missing=missing, problems=problems, left_out=skipped)


# ---------------------------------------------------------------- curves and the step grid


@dataclass
class Curve:
    """One run's return against env steps: its evaluations' mean returns (metric "eval"), or the mean of
    the training episodes that finished at each step ("train")."""

    run: RunRecord
    steps: np.ndarray
    values: np.ndarray
    logged_to: float  # the furthest env step the run logged anything at (episodes end more rarely)
    metric: str = "train"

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
    wanted = wanted[np.isfinite(wanted["value"].to_numpy(dtype=float))]
    for (sweep, cell, name), rows in wanted.groupby(["sweep", "cell", "metric"], observed=True, sort=False):
        run = by_key[(sweep, cell)]
        if name == metrics.EPISODE_RETURN and run.key in curves:
            continue  # episode records win
        means = rows.groupby("step", sort=True)["value"].mean()
        steps = means.index.to_numpy(dtype=float)
        end = max(float(logged_to[(sweep, cell)]), float(steps[-1]))
        curves[run.key] = Curve(run, steps, means.to_numpy(dtype=float), end, metric)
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


def final_score(curve: Curve, end_step: float, window: float, tolerance: float = 0.01) -> float:
    """A run's final score: its last evaluation (metric "eval"), or the mean return of the training
    episodes that ended in the last `window` share of [0, end_step] (the last episode's when none did);
    NaN when the run stopped logging more than `tolerance` of end_step early."""
    if curve.logged_to < end_step * (1.0 - tolerance):
        return math.nan
    if curve.metric == "eval":
        return float(curve.values[-1])
    inside = curve.steps >= end_step * (1.0 - window)
    return float(np.mean(curve.values[inside])) if inside.any() else float(curve.values[-1])


# ---------------------------------------------------------------- reference curves

REFERENCE_COLUMNS = ("scenario", "seed", "env_steps", "train_return", "eval_return")
REFERENCE_SWEEP = "reference"  # the sweep name reference curves' runs carry


def reference_curves(label: str, path: Path, metric: str = "eval") -> list[Curve]:
    """Curves measured by another code base (e.g. HARL's own HAPPO, scripts/harl_reference.sh), one per
    scenario and seed of a CSV with REFERENCE_COLUMNS, drawn beside the sweeps' runs as algorithm `label`.

    Raises ReportDataError naming the file and what is wrong with it."""
    try:
        frame = pd.read_csv(path)
    except (OSError, ValueError) as exc:
        raise ReportDataError(
            f"{path}: cannot read the reference curves ({' '.join(str(exc).split())})"
        ) from None
    missing = [c for c in REFERENCE_COLUMNS if c not in frame.columns]
    if missing:
        raise ReportDataError(
            f"{path}: no column {', '.join(missing)}; expected {', '.join(REFERENCE_COLUMNS)}"
        )
    column = "eval_return" if metric == "eval" else "train_return"
    try:
        steps_all = frame["env_steps"].astype(float)
        values_all = frame[column].astype(float)
        seeds = frame["seed"].astype(int)
    except (TypeError, ValueError) as exc:
        raise ReportDataError(f"{path}: a non-numeric env_steps, seed or {column} ({exc})") from None
    curves = []
    for (scenario, seed), rows in frame.assign(seed=seeds).groupby(["scenario", "seed"], sort=True):
        steps, values = steps_all[rows.index].to_numpy(), values_all[rows.index].to_numpy()
        if not np.isfinite(steps).all():
            raise ReportDataError(f"{path}: {scenario} seed {seed} has a row without env_steps")
        logged_to = float(steps.max())
        keep = np.isfinite(values)
        if not keep.any():
            continue
        order = np.argsort(steps[keep], kind="stable")
        run = RunRecord(
            sweep=REFERENCE_SWEEP,
            cell=f"{label}_{scenario}_s{seed}",
            cell_dir=path,
            algorithm=label,
            scenario=str(scenario),
            seed=int(seed),
            overrides={},
            status="done",
            has_log=True,
            log_complete=True,
            problem=None,
            budget_steps=int(logged_to),
        )
        curves.append(Curve(run, steps[keep][order], values[keep][order], logged_to, metric))
    if not curves:
        raise ReportDataError(f"{path}: no finite {column} in any row")
    return curves
