"""Run discovery: the cells of one or more sweeps on disk, each run's identity, and the loaded report data.

A run's identity (algorithm, scenario, seed, overrides) comes from its state.json, else from the log's
"cell" metadata, else from the resolved config. Damaged or truncated logs contribute what `read_run`
recovers, and the problem is kept (`RunRecord.problem`) so the report can say so. Each log's records
become tidy rows in harness/report/curves.py; `load_sweeps` joins them into one ReportData.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import re
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from harness import slices
from harness.report.curves import LogRows, log_rows, tidy_frame
from harness.report.studies import STUDY_KEYS
from harness.runstate import CONFIG_FILE, LOG_FILE, STATE_FILE, cell_dirs, read_grid
from madpo import metrics
from madpo.sink import TOPIC_ITERATION

# Override keys that name the cell rather than change the algorithm.
IDENTITY_KEYS = frozenset({"algo", "env", "seed", "budget"})
PARALLEL_MIN_CELLS = 16  # cells per worker process below which reading stays in-process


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
    grid: str | None = None  # the sweep file's grid the cell came from (state.json), when it has one
    params: dict[str, Any] = field(default_factory=dict)  # STUDY_KEYS values from the resolved config
    budget_steps: int | None = None
    shared: frozenset[str] = frozenset()  # override keys every run of the report sets to the same value
    gaps: str | None = None  # iterations missing inside the log ("iterations 1-8"), e.g. lost before a resume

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


def _load_cell(sweep: str, cell_dir: Path) -> tuple[RunRecord, LogRows | None]:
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
        grid=state.get("grid") if isinstance(state.get("grid"), str) else None,
        params=params,
        budget_steps=budget,
        gaps=_iteration_gaps(records, metadata),
    )
    return run, log_rows(records) if has_log else None


def _iteration_gaps(
    records: dict[str, list[dict[str, Any]]], metadata: dict[str, dict[str, str]]
) -> str | None:
    """The iterations missing between the first and the last of a log's iteration records, and the resumes
    the log notes ("iterations 1-8; resumed at iteration 9"); None when there is no gap.

    The trainer logs one record per iteration, so a gap is records lost: a log cut short before a resume
    keeps its complete chunks, and the resumed run goes on from its checkpoint's iteration."""
    found = set()
    for rec in records.get(TOPIC_ITERATION, []):
        value = rec.get(metrics.ITERATION)
        if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
            found.add(value)
    if not found:
        return None
    missing: list[tuple[int, int]] = []
    expected = 0
    for iteration in sorted(found):
        if iteration > expected:
            missing.append((expected, iteration - 1))
        expected = iteration + 1
    if not missing:
        return None
    spans = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in missing[:5])
    more = f" and {len(missing) - 5} more gaps" if len(missing) > 5 else ""
    count = sum(b - a + 1 for a, b in missing)
    resumes = sorted(
        int(name.split("/", 1)[1]) for name in metadata if name.startswith("resume/") and name[7:].isdigit()
    )
    at = f"; resumed at iteration {', '.join(map(str, resumes))}" if resumes else ""
    return f"{count} iterations missing ({spans}{more}){at}"


def _shared_overrides(runs: list[RunRecord]) -> frozenset[str]:
    """Keys every run overrides to one same value (e.g. a sweep-wide train.n_envs): not a variant."""
    if not runs:
        return frozenset()
    first = runs[0].overrides
    return frozenset(
        k for k, v in first.items() if all(k in r.overrides and r.overrides[k] == v for r in runs[1:])
    )


def _load_cells(cells: list[tuple[str, Path]]) -> list[tuple[RunRecord, LogRows | None]]:
    # Decoding logs is CPU-bound Python: spread big reports over the cores, keep small ones in-process.
    workers = min(len(cells) // PARALLEL_MIN_CELLS, os.cpu_count() or 1, 8)
    if workers < 2:
        return [_load_cell(sweep, cell_dir) for sweep, cell_dir in cells]
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
            return list(pool.map(_load_cell, *zip(*cells, strict=True), chunksize=8))
    except (OSError, BrokenProcessPool):  # no processes to be had here: read in this one
        return [_load_cell(sweep, cell_dir) for sweep, cell_dir in cells]


def _slice_value(run: RunRecord, key: str) -> object:
    return {"algo": run.algorithm, "env": run.scenario, "seed": run.seed, "grid": run.grid}[key]


# <algo>_<env>_s<seed>_<hash> (runstate.cell_id); an algorithm's name may hold "_", a scenario's does not
CELL_ID_RE = re.compile(r"^(?P<algo>.+)_(?P<env>[^_]+)_s(?P<seed>\d+)_[0-9a-f]+$")


@dataclass
class _Candidate:
    """A cell a slice is chosen from: on disk (`cell_dir`) or only named by the grid (`cell_id`)."""

    sweep: str
    values: dict[str, object]  # the slice keys' values; a key it cannot tell (None) matches no value
    cell_dir: Path | None = None
    cell_id: str | None = None
    loaded: tuple[RunRecord, LogRows | None] | None = None


def _load_slice(
    cells: list[tuple[str, Path]], never_started: list[tuple[str, str]], only: Sequence[str]
) -> tuple[list[tuple[RunRecord, LogRows | None]], list[tuple[str, str]]]:
    """The cells of the slice `only`, loaded, and the grid's never-started cells in it. A cell is told
    from its state.json (cheap), else from its loaded log; a never-started one from its id. So the logs
    outside the slice are not decoded, and a damaged cell outside it does not stop the report."""
    by_grid = "grid" in slices.parse(only)  # a cell id does not tell its grid
    candidates: list[_Candidate] = []
    unknown: list[tuple[str, Path]] = []
    for sweep, cell_dir in cells:
        values = _state_values(cell_dir)
        if values is None and not by_grid:  # a damaged state.json: its directory's name still tells
            values = _id_values(cell_dir.name)
        if values is None:
            unknown.append((sweep, cell_dir))
        candidates.append(_Candidate(sweep, values or {}, cell_dir=cell_dir))
    told = dict(zip(unknown, _load_cells(unknown), strict=True))
    for candidate in candidates:
        pair = told.get((candidate.sweep, candidate.cell_dir)) if candidate.cell_dir else None
        if pair is not None:
            candidate.loaded = pair
            candidate.values = {key: _slice_value(pair[0], key) for key in slices.ONLY_KEYS}
    for sweep, cell in never_started:
        candidates.append(_Candidate(sweep, _id_values(cell) or {}, cell_id=cell))
    try:
        chosen = slices.select(candidates, only, lambda c, key: c.values.get(key), "run of the report")
    except slices.SliceError as exc:
        raise ReportDataError(str(exc)) from None
    to_load = [(c.sweep, c.cell_dir) for c in chosen if c.cell_dir is not None and c.loaded is None]
    fresh = dict(zip(to_load, _load_cells(to_load), strict=True))
    loaded = [c.loaded or fresh[(c.sweep, c.cell_dir)] for c in chosen if c.cell_dir is not None]
    return loaded, [(c.sweep, c.cell_id) for c in chosen if c.cell_id is not None]


def _may_be_in_slice(cell_dir: Path, wanted: dict[str, set[str]]) -> bool:
    """Whether a cell may belong to a slice: its state.json (else its id) puts it in, or tells nothing."""
    values = _state_values(cell_dir) or _id_values(cell_dir.name)
    if values is None:
        return True
    if "grid" in wanted and values.get("grid") is None:  # an id does not tell its grid
        return True
    return slices.matches(values.get, wanted)


def _id_values(cell: str) -> dict[str, object] | None:
    """The slice keys' values a cell id tells (not its grid); None for a name that is not a cell id."""
    match = CELL_ID_RE.match(cell)
    if match is None:
        return None
    return {"algo": match["algo"], "env": match["env"], "seed": int(match["seed"]), "grid": None}


def _state_values(cell_dir: Path) -> dict[str, object] | None:
    """The slice keys' values from a cell's state.json; None when it has none or it does not tell them."""
    try:
        state = json.loads((cell_dir / STATE_FILE).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(state, dict) or not all(
        isinstance(state.get(k), (str, int)) for k in ("algo", "env", "seed")
    ):
        return None
    grid = state.get("grid")
    return {
        "algo": state["algo"],
        "env": state["env"],
        "seed": state["seed"],
        "grid": grid if isinstance(grid, str) else None,
    }


def load_sweeps(results_dir: Path, sweeps: list[str], only: Sequence[str] = ()) -> ReportData:
    """Read every cell of `sweeps` under `results_dir` (all sweeps there when `sweeps` is empty); with
    `only` (harness.slices' KEY=VALUES), only the cells that match: the others' logs are not decoded (a cell
    is told by its state.json) and they are not listed as missing."""
    results_dir = Path(results_dir)
    names = sweeps or find_sweeps(results_dir)
    if not names:
        raise ReportDataError(f"no sweeps under {results_dir}")
    try:
        wanted = slices.parse(only) if only else {}
    except slices.SliceError as exc:
        raise ReportDataError(str(exc)) from None
    cells: list[tuple[str, Path]] = []
    missing: list[str] = []
    skipped: list[str] = []
    never_started: list[tuple[str, str]] = []  # (sweep, cell id) in a grid without a directory
    for sweep in names:
        sweep_dir = results_dir / sweep
        if not sweep_dir.is_dir():
            known = ", ".join(find_sweeps(results_dir)) if results_dir.is_dir() else "none"
            raise ReportDataError(f"sweep {sweep!r} not found in {results_dir} (sweeps there: {known})")
        found = cell_dirs(sweep_dir, with_log_only=True)
        grid = read_grid(sweep_dir)
        on_disk = {p.name for p in found}
        never_started += [(sweep, cell) for cell in grid or [] if cell not in on_disk]
        if grid is not None:
            # Cells of an earlier expansion (e.g. another --budget) would mix two experiments: leave them out.
            stale = sorted(on_disk - set(grid))
            if wanted:  # a stale cell outside the slice is no concern of this report
                stale = [cell for cell in stale if _may_be_in_slice(sweep_dir / cell, wanted)]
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
    if only:
        loaded, never_started = _load_slice(cells, never_started, only)
    else:
        loaded = _load_cells(cells)
    missing += [f"{sweep}/{cell}: in the sweep's grid, never started" for sweep, cell in never_started]
    runs: list[RunRecord] = []
    rows: list[LogRows] = []
    with_rows: list[RunRecord] = []
    problems: list[str] = []
    seen: dict[str, str] = {}
    for run, tidy in loaded:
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
    tidy = tidy_frame(with_rows, rows)
    return ReportData(runs=runs, tidy=tidy, missing=missing, problems=problems, left_out=skipped)
