"""The sweep file language: its schema, and strict parsing of a sweep file into a SweepSpec.

A sweep file (sweeps/*.yaml) is one YAML mapping:

    name: smoke                  # results/<name>/ ; letters, digits, '.', '_', '-'
    budget: smoke                # smoke | short | paper (madpo/conf/budget); `--budget` overrides it
    algorithms: [happo, madpo]   # madpo/conf/algo names
    scenarios: [HalfCheetah-6x1, Ant-4x2]
    seeds: 2                     # a count n (seeds 1..n) or a list of integers
    axes:                        # more overrides crossed with everything else, one cell per combination
      algo.lam: [0.1, 0.2]
    overrides:                   # config overrides applied to every cell (dotted keys of madpo/conf)
      train.n_envs: 10
    per_algorithm:               # overrides for one algorithm's cells
      madpo: {algo.divergence_samples: 500}
    per_scenario:                # overrides for one scenario's cells
      Ant-4x2: {train.rollout_steps: 100}
    grids:                       # several grids in one sweep: each may set algorithms, scenarios, seeds,
      - name: lam                # axes (replacing the sweep's) and overrides, per_algorithm, per_scenario
        algorithms: [madpo]      # (added on top of the sweep's); cells are the union, duplicates once
        axes: {algo.lam: [0, 0.1, 0.2, 0.5, 1]}
    include:                     # keep only cells matching at least one pattern
      - {algo: madpo, env: [Ant-4x2]}
    exclude:                     # drop cells matching any pattern
      - {algo: happo, seed: 3}
    max_cells: 5000              # refuse a bigger grid before expanding it (the default guards typos)
    executor:
      workers: 2                 # local worker processes (default: the number of cores); --workers overrides
      slurm: {partition: cpu, time_limit_min: 120, array_parallelism: 50, cpus_per_task: 1, mem_gb: 4}

Patterns match the cell's resolved config: keys are config paths (`algo.lam`, `train.n_envs`) or the
shorthands algo, env (or scenario) and seed; a value is one value or a list of accepted values.
Later override sources win: overrides < per_scenario < per_algorithm < the grid's < axes.

Validation is strict and happens before anything runs: load_sweep checks the file's shape here, then
harness.sweep.expand composes every cell's config with madpo.config.compose_config; any problem is one
line "sweeps/x.yaml: <key>: <what>".
"""

from __future__ import annotations

import math
import os
import re
import stat
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from harness.executors import ExecutorSettings, SlurmSettings
from madpo.config import SEED, algorithms, budgets, is_number
from madpo.envs.catalog import ScenarioError, check_scenario

TOP_KEYS = (
    "name",
    "budget",
    "algorithms",
    "scenarios",
    "seeds",
    "axes",
    "overrides",
    "per_algorithm",
    "per_scenario",
    "grids",
    "include",
    "exclude",
    "executor",
    "max_cells",
)
GRID_KEYS = ("name", "algorithms", "scenarios", "seeds", "axes", "overrides", "per_algorithm", "per_scenario")
EXECUTOR_KEYS = ("workers", "slurm")
SLURM_KEYS = tuple(SlurmSettings.__dataclass_fields__)
# Keys a sweep sets through its own fields, never through overrides.
RESERVED_KEYS = {
    "algo": "algorithms",
    "env": "scenarios",
    "budget": "budget",
    "seed": "seeds",
    "algo.name": "algorithms",
    "env.name": "scenarios",
    "budget.name": "budget",
}
PATTERN_SHORTHANDS = {"algo": "algo.name", "env": "env.name", "scenario": "env.name", "seed": "seed"}
# Matched whole: `$` would also match before a final newline (a name "nl\n"); `\Z` only at the end, so
# NAME_RE.match and NAME_RE.fullmatch agree.
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*\Z")
KEY_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")
MAX_NAME_LENGTH = 100  # a directory name, well under the file systems' 255 bytes
# A grid bigger than this is almost always a typo (`seeds: 100000000`); `max_cells:` raises the limit.
DEFAULT_MAX_CELLS = 5000
# A sweep file is a page of settings: bigger files (or a device like /dev/zero) are refused before reading.
MAX_FILE_BYTES = 1 << 20
# Values in the file with its aliases expanded: `&a [*a, *a, ...]` nested a few times is a billion.
MAX_VALUES = 100_000
MAX_SHOWN = 80  # characters of a value quoted in an error message


class SweepError(ValueError):
    """Bad sweep input; the message is one line "<file>: <key>: <what>"."""


def sweep_error(path: Path, key: str, what: str) -> SweepError:
    """The error for `key` of the sweep file at `path`; `what` is folded onto one line (and cut)."""
    return SweepError(f"{path}: {shorten(key)}: {shorten(what, 4 * MAX_SHOWN)}")


def shorten(text: str, limit: int = MAX_SHOWN) -> str:
    """`text` on one line, cut to about `limit` characters with how long it was."""
    text = " ".join(str(text).split())
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text):,} characters)"


def shown(value: Any) -> str:
    """A value as an error message quotes it: its repr, cut to a readable length."""
    return shorten(repr(value))


@dataclass(frozen=True)
class Override:
    key: str  # dotted config path
    value: Any
    origin: str  # where in the sweep file it was set, e.g. "axes.algo.lam"


@dataclass(frozen=True)
class Grid:
    name: str | None
    algorithms: tuple[str, ...]
    scenarios: tuple[str, ...]
    seeds: tuple[int, ...]
    axes: tuple[tuple[str, tuple[Any, ...]], ...]
    overrides: tuple[Override, ...]
    per_algorithm: dict[str, tuple[Override, ...]]
    per_scenario: dict[str, tuple[Override, ...]]

    @property
    def size(self) -> int:
        """Cells before duplicates and filters: algorithms x scenarios x seeds x every axis."""
        return math.prod(
            (len(self.algorithms), len(self.scenarios), len(self.seeds), *(len(v) for _, v in self.axes))
        )


@dataclass(frozen=True)
class Pattern:
    values: dict[str, tuple[Any, ...]]  # config path -> accepted values
    origin: str


@dataclass
class SweepSpec:
    path: Path
    text: str  # the file as given, copied to results/<name>/sweep.yaml
    name: str
    budget: str
    grids: list[Grid]
    include: list[Pattern]
    exclude: list[Pattern]
    executor: ExecutorSettings = field(default_factory=ExecutorSettings)


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys instead of silently keeping the last one."""


def _mapping_without_duplicates(loader: _StrictLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    mapping: dict = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in mapping:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        mapping[key] = loader.construct_object(value_node, deep=deep)
    return mapping


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates)


def _yaml_error(exc: yaml.YAMLError) -> str:
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"malformed YAML{where}: {' '.join(str(problem).split())}"


class _Parser:
    def __init__(self, path: Path, max_cells: int = DEFAULT_MAX_CELLS) -> None:
        self.path = path
        self.max_cells = max_cells

    def error(self, key: str, what: str) -> SweepError:
        return sweep_error(self.path, key, what)

    def mapping(self, value: Any, key: str, allowed: Iterable[str] | None = None) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.error(key or "top level", f"must be a mapping, got {_type_name(value)}")
        for k in value:
            if not isinstance(k, str):
                raise self.error(key, f"keys must be strings, got {shown(k)}")
        if allowed is not None:
            allowed = tuple(allowed)
            unknown = [k for k in value if k not in allowed]
            if unknown:
                raise self.error(
                    f"{key}.{unknown[0]}" if key else unknown[0],
                    f"unknown key; valid keys: {', '.join(allowed)}",
                )
        return value

    def names(self, value: Any, key: str, valid: list[str] | None, check: Any = None) -> tuple[str, ...]:
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not value:
            raise self.error(key, "must be a non-empty list of names")
        for i, name in enumerate(value):
            if not isinstance(name, str):
                raise self.error(f"{key}[{i}]", f"must be a name, got {_type_name(name)}")
            if valid is not None and name not in valid:
                raise self.error(
                    f"{key}[{i}]", f"unknown {key[:-1]} {shown(name)}; valid: {', '.join(valid)}"
                )
            if check is not None:
                try:
                    check(name)
                except ScenarioError as exc:
                    raise self.error(f"{key}[{i}]", str(exc)) from None
        if len(set(value)) != len(value):
            raise self.error(key, "lists a name twice")
        return tuple(value)

    def seeds(self, value: Any, key: str) -> tuple[int, ...]:
        if isinstance(value, int) and not isinstance(value, bool):
            if value < 1:
                raise self.error(key, f"a seed count must be >= 1, got {value}")
            self.check_cell_count(value, key, f"{value} seeds")  # before building the list
            return tuple(range(1, value + 1))
        if not isinstance(value, list) or not value:
            raise self.error(key, "must be a count or a non-empty list of integers")
        for i, seed in enumerate(value):
            if not isinstance(seed, int) or isinstance(seed, bool):
                raise self.error(f"{key}[{i}]", f"must be an integer, got {_type_name(seed)}")
            if not SEED.admits(seed):  # checked here, not only per cell, to name the list entry
                raise self.error(f"{key}[{i}]", f"a seed must be in [0, {SEED.high}], got {seed}")
        if len(set(value)) != len(value):
            raise self.error(key, "lists a seed twice")
        return tuple(value)

    def check_cell_count(self, count: int, key: str, what: str) -> None:
        if count > self.max_cells:
            raise self.error(
                key,
                f"{what} make {count:,} cells, more than the limit of {self.max_cells:,}; "
                "set max_cells: N in the sweep file to allow more",
            )

    def override_key(self, key: str, where: str) -> str:
        if key in RESERVED_KEYS:
            raise self.error(
                where, f"set through the sweep's {RESERVED_KEYS[key]!r} field, not as an override"
            )
        if not KEY_RE.fullmatch(key):
            raise self.error(where, "not a dotted config key")
        return key

    def overrides(self, value: Any, key: str) -> tuple[Override, ...]:
        result = []
        for k, v in self.mapping(value, key).items():
            where = f"{key}.{k}"
            self.override_key(k, where)
            if isinstance(v, dict):
                raise self.error(where, "a mapping is not a value; set each key of it as its own override")
            result.append(Override(k, v, where))
        return tuple(result)

    def axes(self, value: Any, key: str) -> tuple[tuple[str, tuple[Any, ...]], ...]:
        result = []
        for k, values in self.mapping(value, key).items():
            where = f"{key}.{k}"
            self.override_key(k, where)
            if not isinstance(values, list) or not values:
                raise self.error(where, "an axis must be a non-empty list of values")
            for i, v in enumerate(values):
                if isinstance(v, dict):
                    raise self.error(f"{where}[{i}]", "a mapping is not a value")
            result.append((k, tuple(values)))
        return tuple(result)

    def keyed_overrides(
        self, value: Any, key: str, valid: list[str], check: Any = None
    ) -> dict[str, tuple[Override, ...]]:
        result = {}
        for name, overrides in self.mapping(value, key).items():
            if name not in valid:
                raise self.error(f"{key}.{name}", f"unknown name; valid: {', '.join(valid)}")
            if check is not None:
                try:
                    check(name)
                except ScenarioError as exc:
                    raise self.error(f"{key}.{name}", str(exc)) from None
            result[name] = self.overrides(overrides, f"{key}.{name}")
        return result

    def patterns(self, value: Any, key: str) -> list[Pattern]:
        if not isinstance(value, list):
            raise self.error(key, "must be a list of patterns (mappings of config keys to values)")
        patterns = []
        for i, item in enumerate(value):
            where = f"{key}[{i}]"
            item = self.mapping(item, where)
            if not item:
                raise self.error(where, "an empty pattern would match every cell")
            values = {}
            for k, v in item.items():
                path = PATTERN_SHORTHANDS.get(k, k)
                if not KEY_RE.fullmatch(path):
                    raise self.error(f"{where}.{k}", "not a dotted config key")
                accepted = tuple(v) if isinstance(v, list) else (v,)
                if not accepted:
                    raise self.error(f"{where}.{k}", "an empty list matches nothing")
                values[path] = accepted
            patterns.append(Pattern(values, where))
        return patterns

    def executor(self, value: Any) -> ExecutorSettings:
        value = self.mapping(value, "executor", EXECUTOR_KEYS)
        workers = value.get("workers")
        if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
            raise self.error("executor.workers", f"must be a positive integer, got {shown(workers)}")
        slurm = self.mapping(value.get("slurm", {}) or {}, "executor.slurm", SLURM_KEYS)
        defaults = SlurmSettings()
        kwargs: dict[str, Any] = {}
        for k, v in slurm.items():
            where = f"executor.slurm.{k}"
            default = getattr(defaults, k)
            if k == "partition":
                if v is not None and not isinstance(v, str):
                    raise self.error(where, f"must be a partition name, got {_type_name(v)}")
            elif k == "mem_gb":
                if v is not None and (not is_number(v) or v <= 0):
                    raise self.error(where, f"must be a positive number, got {shown(v)}")
            elif k == "additional":
                v = self.mapping(v, where)
                for option, setting in v.items():
                    if not isinstance(setting, str):
                        raise self.error(
                            f"{where}.{option}",
                            "an sbatch option's value must be a string (quote it), "
                            f"got {_type_name(setting)}",
                        )
            elif isinstance(default, int) and (not isinstance(v, int) or isinstance(v, bool) or v < 1):
                raise self.error(where, f"must be a positive integer, got {shown(v)}")
            kwargs[k] = v
        return ExecutorSettings(workers=workers, slurm=SlurmSettings(**kwargs))


def _type_name(value: Any) -> str:
    if value is None:
        return "null"
    return {dict: "a mapping", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(value), type(value).__name__
    )


def load_sweep(path: Path | str, budget: str | None = None) -> SweepSpec:
    """Parse a sweep file and check its shape (expand checks the configs); `budget` overrides its own."""
    path = Path(path)
    parser = _Parser(path)
    raw = _read_bounded(path)
    try:
        text = raw.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")  # as read_text() reads
    except UnicodeDecodeError as exc:
        raise SweepError(
            f"{path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start})"
        ) from None
    data = _load_yaml(path, text)
    if data is None:
        raise parser.error("name", "missing (the file is empty)")
    data = parser.mapping(data, "", TOP_KEYS)
    max_cells = data.get("max_cells", DEFAULT_MAX_CELLS)
    if not isinstance(max_cells, int) or isinstance(max_cells, bool) or max_cells < 1:
        raise parser.error("max_cells", f"must be an integer >= 1, got {shown(max_cells)}")
    parser.max_cells = max_cells
    for required in ("name", "budget"):
        if required not in data:
            raise parser.error(required, "missing (required)")
    name = data["name"]
    if not isinstance(name, str) or not NAME_RE.fullmatch(name):
        raise parser.error("name", "must be a name of letters, digits, '.', '_' and '-'")
    if len(name) > MAX_NAME_LENGTH:
        raise parser.error("name", f"is {len(name)} characters long; at most {MAX_NAME_LENGTH}")
    chosen_budget = budget if budget is not None else data["budget"]
    if chosen_budget not in budgets():
        key = "--budget" if budget is not None else "budget"
        raise parser.error(
            key, f"unknown budget {shown(chosen_budget)}; valid budgets: {', '.join(budgets())}"
        )

    base = {k: data[k] for k in GRID_KEYS if k in data and k != "name"}
    grid_items = data.get("grids")
    if grid_items is None:
        grid_items = [{}]
        labels = [None]
    else:
        if not isinstance(grid_items, list) or not grid_items:
            raise parser.error("grids", "must be a non-empty list of grid mappings")
        labels = []
        for i, item in enumerate(grid_items):
            parser.mapping(item, f"grids[{i}]", GRID_KEYS)
            labels.append(str(item.get("name", i)))
    grids = [
        _parse_grid(parser, base, item, "" if label is None else f"grids[{i}].", label)
        for i, (item, label) in enumerate(zip(grid_items, labels, strict=True))
    ]
    parser.check_cell_count(
        sum(grid.size for grid in grids), "top level", "algorithms x scenarios x seeds x axes"
    )
    return SweepSpec(
        path=path,
        text=text,
        name=name,
        budget=chosen_budget,
        grids=grids,
        include=parser.patterns(data.get("include", []), "include"),
        exclude=parser.patterns(data.get("exclude", []), "exclude"),
        executor=parser.executor(data.get("executor", {}) or {}),
    )


def _read_bounded(path: Path) -> bytes:
    """The bytes of a regular file of at most MAX_FILE_BYTES; anything else is one line, read no further."""
    try:
        # stat first: opening a FIFO would wait for a writer
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise SweepError(f"{path}: not a regular file; a sweep file is a YAML file")
        with open(path, "rb") as file:
            info = os.fstat(file.fileno())
            if not stat.S_ISREG(info.st_mode):
                raise SweepError(f"{path}: not a regular file; a sweep file is a YAML file")
            if info.st_size > MAX_FILE_BYTES:
                raise SweepError(
                    f"{path}: {info.st_size:,} bytes, more than a sweep file's limit of {MAX_FILE_BYTES:,}"
                )
            raw = file.read(MAX_FILE_BYTES + 1)  # the file may grow after the check
    except OSError as exc:
        raise SweepError(f"{path}: cannot read the sweep file ({exc.strerror or exc})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise SweepError(f"{path}: more than a sweep file's limit of {MAX_FILE_BYTES:,} bytes")
    return raw


def _load_yaml(path: Path, text: str) -> Any:
    """The file's YAML document, refused in one line when its aliases expand past MAX_VALUES values."""
    loader = _StrictLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        if _expanded_size(node) > MAX_VALUES:
            raise SweepError(
                f"{path}: with its aliases (*name) expanded the file holds more than {MAX_VALUES:,} values; "
                "a sweep file needs no such structure"
            )
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        raise SweepError(f"{path}: {shorten(_yaml_error(exc), 4 * MAX_SHOWN)}") from None
    except RecursionError:
        raise SweepError(f"{path}: nested too deeply to be a sweep file") from None
    finally:
        loader.dispose()


def _expanded_size(root: yaml.Node) -> int:
    """Nodes under `root`, each alias counted as a copy of what it names; more than MAX_VALUES once past
    it (and for an alias inside what it names). Each node is sized once: a bomb costs what its text does."""
    sizes: dict[int, int] = {}
    on_path: set[int] = set()

    def size(node: yaml.Node) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in on_path:
            return MAX_VALUES + 1  # a structure containing itself: endless when expanded
        total = 1
        if isinstance(node, (yaml.SequenceNode, yaml.MappingNode)):
            on_path.add(key)
            children = (
                node.value
                if isinstance(node, yaml.SequenceNode)
                else [part for pair in node.value for part in pair]
            )
            for child in children:
                total += size(child)
                if total > MAX_VALUES:
                    break
            on_path.discard(key)
        sizes[key] = total
        return total

    return size(root)


def _parse_grid(
    parser: _Parser, base: dict[str, Any], item: dict[str, Any], prefix: str, label: str | None
) -> Grid:
    def pick(key: str) -> tuple[Any, str]:
        if key in item:
            return item[key], f"{prefix}{key}"
        if key in base:
            return base[key], key
        where = f"{prefix}{key}" if prefix else key
        raise parser.error(where, "missing (required, in the sweep or in each grid)")

    algos, where = pick("algorithms")
    algos = parser.names(algos, where, algorithms())
    scenarios, where = pick("scenarios")
    scenarios = parser.names(scenarios, where, None, check_scenario)
    seeds, where = pick("seeds")
    seeds = parser.seeds(seeds, where)
    if "axes" in item:
        axes = parser.axes(item["axes"], f"{prefix}axes")
    else:
        axes = parser.axes(base.get("axes", {}) or {}, "axes")
    overrides = parser.overrides(base.get("overrides", {}) or {}, "overrides")
    per_algorithm = parser.keyed_overrides(base.get("per_algorithm", {}) or {}, "per_algorithm", algorithms())
    per_scenario = parser.keyed_overrides(
        base.get("per_scenario", {}) or {}, "per_scenario", list(_all_scenarios()), check_scenario
    )
    if prefix:
        overrides += parser.overrides(item.get("overrides", {}) or {}, f"{prefix}overrides")
        for name, extra in parser.keyed_overrides(
            item.get("per_algorithm", {}) or {}, f"{prefix}per_algorithm", algorithms()
        ).items():
            per_algorithm[name] = per_algorithm.get(name, ()) + extra
        for name, extra in parser.keyed_overrides(
            item.get("per_scenario", {}) or {},
            f"{prefix}per_scenario",
            list(_all_scenarios()),
            check_scenario,
        ).items():
            per_scenario[name] = per_scenario.get(name, ()) + extra
    return Grid(label, algos, scenarios, seeds, axes, overrides, per_algorithm, per_scenario)


def _all_scenarios() -> tuple[str, ...]:
    from madpo.envs.catalog import all_scenarios

    return all_scenarios()
