"""Grid expansion: each grid of a parsed sweep as algorithms x scenarios x axes x seeds, one cell per
combination, its config composed and validated by madpo.config.compose_config; cells come seed by seed.

Override types are checked against the config tree before composing (a float key accepts an int or a
YAML-1.1 "1e-4" string, so the same setting gives the same cell id); include/exclude patterns are
matched against each cell's resolved config.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig, OmegaConf

from harness import runstate, slices
from harness.sweep.language import Grid, Override, Pattern, SweepError, SweepSpec, shown, sweep_error
from madpo.config import ConfigError, compose_config, config_dirs, is_number, to_yaml, validate

FLOAT_RE = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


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
        return is_number(value), float(value) if is_number(value) else value, "a number"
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
    return not any(pattern.search(p.read_text()) for root in config_dirs() for p in root.rglob("*.yaml"))


class _Composer:
    """Composes cell configs with compose_config; the base config of each (algo, env) checks overrides."""

    def __init__(self, spec: SweepSpec) -> None:
        self.spec = spec
        self._configs: dict[tuple[str, ...], DictConfig] = {}
        self._seed_independent = seed_is_independent()

    def error(self, key: str, what: str) -> SweepError:
        return sweep_error(self.spec.path, key, what)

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
            raise self.error(f"algo={algo}, env={env}", str(exc)) from None

    def check(self, algo: str, env: str, seed: int, overrides: list[Override]) -> dict[str, Any]:
        """Check every override key exists and has the right type; return key -> value (coerced)."""
        base = self.base(algo, env, seed)
        values: dict[str, Any] = {}
        for item in overrides:
            found, default = _lookup(base, item.key)
            if not found:
                raise self.error(
                    item.origin,
                    f"no config key {item.key!r} for algo={algo}, env={env} (the config tree lacks it)",
                )
            ok, value, expected = _coerce(default, item.value)
            if not ok:
                raise self.error(
                    item.origin,
                    f"must be {expected} like the config's {shown(default)}, got {shown(item.value)}",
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
                raise self.error(self._origin_of(str(exc), origins), str(exc)) from None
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
        raise sweep_error(spec.path, "include/exclude", "no cell is left after the filters")
    # Seed-major order: a sweep cut short (a session ends, a deadline passes) has then run the same seeds
    # of every arm, which is what a comparison needs; within a seed, the file's order is kept.
    seed_rank = {seed: i for i, seed in enumerate(dict.fromkeys(cell.seed for cell in kept))}
    return sorted(kept, key=lambda cell: seed_rank[cell.seed])


def select_cells(cells: list[Cell], only: list[str]) -> list[Cell]:
    """The cells that match every `KEY=V1,V2` of `only` (harness.slices), in order: a slice of the grid to
    run now, the rest later, without changing the grid recorded for the sweep. SweepError, one line."""
    try:
        return slices.select(cells, only, lambda cell, key: getattr(cell, key), "cell of the grid")
    except slices.SliceError as exc:
        raise SweepError(str(exc)) from None


def _axis_origin(spec: SweepSpec, grid: Grid) -> str:
    if grid.name is None:
        return "axes"
    index = spec.grids.index(grid)
    return f"grids[{index}].axes"


def _check_patterns(spec: SweepSpec, cells: list[Cell]) -> None:
    for pattern in [*spec.include, *spec.exclude]:
        for key in pattern.values:
            if not any(_lookup(cell.config, key)[0] for cell in cells):
                raise sweep_error(
                    spec.path, f"{pattern.origin}.{key}", "not a config key of any cell of the sweep"
                )


def _matches(pattern: Pattern, cfg: DictConfig) -> bool:
    for key, accepted in pattern.values.items():
        found, value = _lookup(cfg, key)
        if not found or not any(_same_value(value, a) for a in accepted):
            return False
    return True


def _same_value(value: Any, accepted: Any) -> bool:
    if is_number(value) and is_number(accepted):
        return float(value) == float(accepted)
    return value == accepted
