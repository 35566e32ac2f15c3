"""Sweep files: schema, strict parsing, expansion into cells, and running a sweep's cells.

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

Validation is strict and happens before anything runs: every cell's config is composed with
madpo.config.compose_config; any problem is one line "sweeps/x.yaml: <key>: <what>".
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from omegaconf import DictConfig, OmegaConf

from harness import runstate
from harness.executors import Executor, ExecutorSettings, SlurmSettings
from harness.runstate import GRID_FILE, SWEEP_FILE
from madpo.config import CONF_DIR, SEED, ConfigError, algorithms, budgets, compose_config, to_yaml, validate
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
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
MAX_NAME_LENGTH = 100  # a directory name, well under the file systems' 255 bytes
# A grid bigger than this is almost always a typo (`seeds: 100000000`); `max_cells:` raises the limit.
DEFAULT_MAX_CELLS = 5000
FLOAT_RE = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


class SweepError(ValueError):
    """Bad sweep input; the message is one line "<file>: <key>: <what>"."""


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


@dataclass(frozen=True)
class Cell:
    """One run of the grid, fully resolved."""

    cell_id: str
    sweep: str
    algo: str
    env: str
    seed: int
    overrides: dict[str, Any]  # the sweep's overrides for this cell (key -> value), beyond algo/env/seed
    config: DictConfig
    grid: str | None = None

    @property
    def config_yaml(self) -> str:
        return to_yaml(self.config)

    @property
    def total_steps(self) -> int:
        return int(self.config.budget.total_steps)


# ---------------------------------------------------------------------------------------------------
# parsing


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
        return SweepError(f"{self.path}: {key}: {' '.join(what.split())}")

    def mapping(self, value: Any, key: str, allowed: Iterable[str] | None = None) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.error(key or "top level", f"must be a mapping, got {_type_name(value)}")
        for k in value:
            if not isinstance(k, str):
                raise self.error(key, f"keys must be strings, got {k!r}")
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
                raise self.error(f"{key}[{i}]", f"unknown {key[:-1]} {name!r}; valid: {', '.join(valid)}")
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
        if not re.match(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$", key):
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
                if not re.match(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$", path):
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
            raise self.error("executor.workers", f"must be a positive integer, got {workers!r}")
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
                if v is not None and (not _is_number(v) or v <= 0):
                    raise self.error(where, f"must be a positive number, got {v!r}")
            elif k == "additional":
                v = self.mapping(v, where)
                v = {str(a): str(b) for a, b in v.items()}
            elif isinstance(default, int) and (not isinstance(v, int) or isinstance(v, bool) or v < 1):
                raise self.error(where, f"must be a positive integer, got {v!r}")
            kwargs[k] = v
        return ExecutorSettings(workers=workers, slurm=SlurmSettings(**kwargs))


def _type_name(value: Any) -> str:
    if value is None:
        return "null"
    return {dict: "a mapping", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(value), type(value).__name__
    )


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def load_sweep(path: Path | str, budget: str | None = None) -> SweepSpec:
    """Parse a sweep file and check its shape (expand checks the configs); `budget` overrides its own."""
    path = Path(path)
    parser = _Parser(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SweepError(f"{path}: cannot read the sweep file ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise SweepError(
            f"{path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start})"
        ) from None
    try:
        data = yaml.load(text, Loader=_StrictLoader)  # noqa: S506 -- a SafeLoader subclass
    except yaml.YAMLError as exc:
        raise SweepError(f"{path}: {_yaml_error(exc)}") from None
    if data is None:
        raise parser.error("name", "missing (the file is empty)")
    data = parser.mapping(data, "", TOP_KEYS)
    max_cells = data.get("max_cells", DEFAULT_MAX_CELLS)
    if not isinstance(max_cells, int) or isinstance(max_cells, bool) or max_cells < 1:
        raise parser.error("max_cells", f"must be an integer >= 1, got {max_cells!r}")
    parser.max_cells = max_cells
    for required in ("name", "budget"):
        if required not in data:
            raise parser.error(required, "missing (required)")
    name = data["name"]
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise parser.error("name", "must be a name of letters, digits, '.', '_' and '-'")
    if len(name) > MAX_NAME_LENGTH:
        raise parser.error("name", f"is {len(name)} characters long; at most {MAX_NAME_LENGTH}")
    chosen_budget = budget if budget is not None else data["budget"]
    if chosen_budget not in budgets():
        key = "--budget" if budget is not None else "budget"
        raise parser.error(key, f"unknown budget {chosen_budget!r}; valid budgets: {', '.join(budgets())}")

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
    from madpo.envs.catalog import ISAAC_DEXHANDS_SCENARIOS, runnable_scenarios

    return runnable_scenarios() + ISAAC_DEXHANDS_SCENARIOS


# ---------------------------------------------------------------------------------------------------
# expansion


def hydra_value(value: Any) -> str:
    """A Python value as Hydra override syntax."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(hydra_value(v) for v in value) + "]"
    raise TypeError(f"cannot express {type(value).__name__} as an override")


def _lookup(cfg: DictConfig, key: str) -> tuple[bool, Any]:
    node: Any = cfg
    for part in key.split("."):
        if not isinstance(node, DictConfig) or part not in node:
            return False, None
        node = node[part]
    if isinstance(node, DictConfig):
        return True, OmegaConf.to_container(node)
    if OmegaConf.is_list(node):
        return True, OmegaConf.to_container(node)
    return True, node


def _coerce(default: Any, value: Any) -> tuple[bool, Any, str]:
    """Check `value` against the type of the config's `default`; return (ok, value to use, expected type)."""
    if default is None:
        return True, value, "any"
    if isinstance(default, bool):
        return isinstance(value, bool), value, "a boolean"
    if isinstance(default, int):
        return isinstance(value, int) and not isinstance(value, bool), value, "an integer"
    if isinstance(default, float):
        # YAML 1.1 reads 1e-4 (no dot) as a string: accept it where the config holds a number.
        if isinstance(value, str) and FLOAT_RE.match(value.strip()):
            return True, float(value), "a number"
        # An int where a float belongs is the same setting, so it must give the same cell id.
        return _is_number(value), float(value) if _is_number(value) else value, "a number"
    if isinstance(default, str):
        return isinstance(value, str), value, "a string"
    if isinstance(default, list):
        return isinstance(value, list), value, "a list"
    if isinstance(default, dict):
        return False, value, "a mapping (set its keys one by one)"
    return True, value, "any"


def seed_is_independent() -> bool:
    """Whether no config file interpolates `seed`, so a config's other values cannot depend on it.

    Then each cell's seeds share one composition: the others are the composed config with only its seed
    replaced and validated again, which saves a Hydra composition (~60 ms) per seed on big grids.
    """
    pattern = re.compile(r"\$\{[^}]*\bseed\b")
    return not any(pattern.search(p.read_text()) for p in CONF_DIR.rglob("*.yaml"))


class _Composer:
    """Composes cell configs with compose_config; the base config of each (algo, env) checks overrides."""

    def __init__(self, spec: SweepSpec) -> None:
        self.spec = spec
        self.parser = _Parser(spec.path)
        self._configs: dict[tuple[str, ...], DictConfig] = {}
        self._seed_independent = seed_is_independent()

    def _compose(self, strings: list[str]) -> DictConfig:
        key = tuple(strings)
        if key not in self._configs:
            self._configs[key] = compose_config(strings)
        return self._configs[key]

    def _strings(self, algo: str, env: str, values: dict[str, Any], seed: int) -> list[str]:
        strings = [f"algo={algo}", f"env={env}", f"budget={self.spec.budget}"]
        return strings + [f"{k}={hydra_value(v)}" for k, v in values.items()] + [f"seed={seed}"]

    def base(self, algo: str, env: str, seed: int) -> DictConfig:
        """The config without the sweep's overrides (composed once: a grid without overrides reuses it)."""
        try:
            return self._compose(self._strings(algo, env, {}, seed))
        except ConfigError as exc:
            raise self.parser.error(f"algo={algo}, env={env}", str(exc)) from None

    def check(self, algo: str, env: str, seed: int, overrides: list[Override]) -> dict[str, Any]:
        """Check every override key exists and has the right type; return key -> value (coerced)."""
        base = self.base(algo, env, seed)
        values: dict[str, Any] = {}
        for item in overrides:
            found, default = _lookup(base, item.key)
            if not found:
                raise self.parser.error(
                    item.origin,
                    f"no config key {item.key!r} for algo={algo}, env={env} (the config tree lacks it)",
                )
            ok, value, expected = _coerce(default, item.value)
            if not ok:
                raise self.parser.error(
                    item.origin, f"must be {expected} like the config's {default!r}, got {item.value!r}"
                )
            values[item.key] = value
        return values

    def compose(
        self, algo: str, env: str, seeds: tuple[int, ...], values: dict[str, Any], origins: dict[str, str]
    ) -> list[DictConfig]:
        """The resolved config of each seed, composed and validated by compose_config."""
        configs: list[DictConfig] = []
        for seed in seeds:
            try:
                if configs and self._seed_independent:
                    configs.append(_with_seed(configs[0], seed))
                else:
                    configs.append(self._compose(self._strings(algo, env, values, seed)))
            except ConfigError as exc:
                raise self.parser.error(self._origin_of(str(exc), origins), str(exc)) from None
        return configs

    def _origin_of(self, message: str, origins: dict[str, str]) -> str:
        for key, origin in origins.items():
            if f"'{key}'" in message or message.startswith(f"{key}="):
                return origin
        return "config"


def _with_seed(cfg: DictConfig, seed: int) -> DictConfig:
    data = OmegaConf.to_container(cfg)
    data["seed"] = seed
    derived = OmegaConf.create(data)
    validate(derived)
    OmegaConf.set_readonly(derived, True)
    OmegaConf.set_struct(derived, True)
    return derived


def expand(spec: SweepSpec) -> list[Cell]:
    """Every cell of the sweep, each config composed and validated, duplicates dropped, filters applied;
    seed by seed (all of seed 1's cells, then seed 2's, ...), the file's order within a seed.

    Raises SweepError (one line, naming the file and the key) before anything runs.
    """
    composer = _Composer(spec)
    cells: dict[str, Cell] = {}
    for grid in spec.grids:
        axis_keys = [k for k, _ in grid.axes]
        for algo, env in itertools.product(grid.algorithms, grid.scenarios):
            for combo in itertools.product(*(values for _, values in grid.axes)):
                overrides = [
                    *grid.overrides,
                    *grid.per_scenario.get(env, ()),
                    *grid.per_algorithm.get(algo, ()),
                    *(
                        Override(k, v, f"{_axis_origin(spec, grid)}.{k}")
                        for k, v in zip(axis_keys, combo, strict=True)
                    ),
                ]
                values = composer.check(algo, env, grid.seeds[0], overrides)
                origins = {item.key: item.origin for item in overrides}
                configs = composer.compose(algo, env, grid.seeds, values, origins)
                for seed, cfg in zip(grid.seeds, configs, strict=True):
                    cell_id = runstate.cell_id(algo, env, seed, to_yaml(cfg))
                    if cell_id not in cells:
                        cells[cell_id] = Cell(
                            cell_id, spec.name, algo, env, seed, dict(values), cfg, grid.name
                        )
    _check_patterns(spec, list(cells.values()))
    kept = [
        cell
        for cell in cells.values()
        if (not spec.include or any(_matches(p, cell.config) for p in spec.include))
        and not any(_matches(p, cell.config) for p in spec.exclude)
    ]
    if not kept:
        raise _Parser(spec.path).error("include/exclude", "no cell is left after the filters")
    # Seed-major order: a sweep cut short (a session ends, a deadline passes) has then run the same seeds
    # of every arm, which is what a comparison needs; within a seed, the file's order is kept.
    seed_rank = {seed: i for i, seed in enumerate(dict.fromkeys(cell.seed for cell in kept))}
    return sorted(kept, key=lambda cell: seed_rank[cell.seed])


def _axis_origin(spec: SweepSpec, grid: Grid) -> str:
    if grid.name is None:
        return "axes"
    index = spec.grids.index(grid)
    return f"grids[{index}].axes"


def _check_patterns(spec: SweepSpec, cells: list[Cell]) -> None:
    parser = _Parser(spec.path)
    for pattern in [*spec.include, *spec.exclude]:
        for key in pattern.values:
            if not any(_lookup(cell.config, key)[0] for cell in cells):
                raise parser.error(f"{pattern.origin}.{key}", "not a config key of any cell of the sweep")


def _matches(pattern: Pattern, cfg: DictConfig) -> bool:
    for key, accepted in pattern.values.items():
        found, value = _lookup(cfg, key)
        if not found or not any(_same_value(value, a) for a in accepted):
            return False
    return True


def _same_value(value: Any, accepted: Any) -> bool:
    if _is_number(value) and _is_number(accepted):
        return float(value) == float(accepted)
    return value == accepted


# ---------------------------------------------------------------------------------------------------
# cells on disk


@dataclass(frozen=True)
class CellPlan:
    cell: Cell
    cell_dir: Path
    status: str  # effective status before this run: pending, interrupted, running (elsewhere), done, failed
    action: str  # "run", "resume", "skip"


def sweep_dir(results_dir: Path, name: str) -> Path:
    return Path(results_dir) / name


def prepare(
    spec: SweepSpec, cells: list[Cell], results_dir: Path, rerun_failed: bool = False
) -> list[CellPlan]:
    """Create the cells' directories (config.yaml, state.json) where missing and decide what each needs.

    Existing cells keep everything they have; with `rerun_failed`, failed cells go back to pending.
    """
    root = sweep_dir(results_dir, spec.name)
    root.mkdir(parents=True, exist_ok=True)
    runstate.write_text_atomic(root / SWEEP_FILE, spec.text)
    runstate.write_json_atomic(
        root / GRID_FILE,
        {
            "sweep": spec.name,
            "budget": spec.budget,
            "source": str(spec.path),
            "cells": [c.cell_id for c in cells],
        },
    )
    return [_prepare_cell(cell, root / cell.cell_id, rerun_failed) for cell in cells]


def _prepare_cell(cell: Cell, cell_dir: Path, rerun_failed: bool) -> CellPlan:
    cell_dir.mkdir(exist_ok=True)
    # Only the lock holder writes a cell's state, so a sweep starting beside a running one cannot
    # overwrite the state of a cell the other is running.
    with runstate.holding_lock(cell_dir) as free:
        if not free:
            return CellPlan(cell, cell_dir, "running", "skip")
        if not (cell_dir / runstate.STATE_FILE).exists():
            runstate.write_text_atomic(cell_dir / runstate.CONFIG_FILE, cell.config_yaml)
            state = runstate.new_state(
                cell.cell_id, cell.sweep, cell.algo, cell.env, cell.seed, cell.overrides, cell.total_steps
            )
            if cell.grid is not None:
                state["grid"] = cell.grid
            runstate.write_state(cell_dir, state)
        try:
            state = runstate.read_state(cell_dir)
        except runstate.RunStateError as exc:
            raise SweepError(
                f"{exc}; delete that file to start the cell again (its checkpoint and log are kept)"
            ) from None
        if not (cell_dir / runstate.CONFIG_FILE).exists():
            runstate.write_text_atomic(cell_dir / runstate.CONFIG_FILE, cell.config_yaml)
        status = runstate.effective_status(state, locked=False)
        if status == "failed" and rerun_failed:
            # It goes on from its last checkpoint, like an interrupted cell (delete the cell to start over).
            runstate.update_state(cell_dir, status="pending")
        elif status in ("done", "failed"):
            return CellPlan(cell, cell_dir, status, "skip")
        action = "resume" if (cell_dir / runstate.CHECKPOINT_FILE).exists() else "run"
        return CellPlan(cell, cell_dir, status, action)


def cell_status_on_disk(cell_dir: Path) -> str:
    """A cell's effective status without creating anything ("new" when it has no directory yet)."""
    if not (cell_dir / runstate.STATE_FILE).exists():
        return "new"
    try:
        state = runstate.read_state(cell_dir)
    except runstate.RunStateError:
        return "damaged"
    return runstate.effective_status(state, runstate.is_locked(cell_dir))


def run_cells(
    plans: list[CellPlan],
    executor: Executor,
    on_tick: Callable[[], None] | None = None,
    tick_seconds: float = 1.0,
) -> dict[str, str]:
    """Submit every planned cell that needs running and wait for them; {cell_id: result}.

    Cells planned as "skip" are left alone. KeyboardInterrupt propagates after the executor has been
    shut down, which leaves every unfinished cell resumable.
    """
    to_run = [plan.cell_dir for plan in plans if plan.action != "skip"]
    try:
        jobs = executor.map_cells(to_run)
        return executor.wait(jobs, on_tick, tick_seconds)
    finally:
        executor.shutdown()
