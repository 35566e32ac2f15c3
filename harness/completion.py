"""Shell completion for the command line's names: algorithms, scenarios, budgets, sweeps and config keys.

Typer calls these as `autocompletion=` callbacks with the word being completed (`incomplete`) and, when
asked for, the words already on the line (`args`). They load the config tree (madpo.config, the scenario
catalog) only when a shell asks, never when the command line starts; any failure completes to nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

# Override keys whose value is a group choice, and where their names come from.
GROUPS = ("algo", "env", "budget", "preset", "seed")
SELECTORS = ("algo.name", "env.name", "budget.name", "seed")  # set through the groups, not as keys


def algorithm_names() -> list[str]:
    from madpo.config import algorithms

    return algorithms()


def scenario_names() -> list[str]:
    from madpo.envs.catalog import all_scenarios

    return list(all_scenarios())


def budget_names() -> list[str]:
    from madpo.config import budgets

    return budgets()


def preset_names() -> list[str]:
    from madpo.config import presets

    return presets()


def sweep_files(sweeps_dir: Path = Path("sweeps")) -> list[str]:
    """The sweep files in ./sweeps (what `madpo sweep` takes), as paths."""
    if not sweeps_dir.is_dir():
        return []
    return sorted(str(p) for p in sweeps_dir.glob("*.yaml"))


def sweep_names(results_dir: Path = Path("results")) -> list[str]:
    """The sweeps under ./results (what `madpo status` and `madpo report` take), by name."""
    if not results_dir.is_dir():
        return []
    from harness import runstate

    return sorted(
        p.name
        for p in results_dir.iterdir()
        if p.is_dir() and ((p / runstate.SWEEP_FILE).exists() or (p / runstate.GRID_FILE).exists())
    )


def config_keys(overrides: list[str] | tuple[str, ...] = ()) -> list[str]:
    """Every dotted key of the config composed with the group choices already on the line."""
    from omegaconf import OmegaConf

    from madpo.config import compose_config

    choices = [o for o in overrides if o.partition("=")[0] in GROUPS and "," not in o]
    try:
        cfg = compose_config(choices)
    except Exception:  # noqa: BLE001 -- a bad choice on the line: the default config's keys
        cfg = compose_config([])
    return sorted(_leaves(OmegaConf.to_container(cfg, resolve=True)))


def _leaves(node: Any, prefix: str = "") -> list[str]:
    if isinstance(node, dict) and node:
        return [key for k, v in node.items() for key in _leaves(v, f"{prefix}{k}.")]
    return [prefix[:-1]]


def _values_of(key: str) -> list[str]:
    return {
        "algo": algorithm_names,
        "env": scenario_names,
        "budget": budget_names,
        "preset": preset_names,
    }.get(key, list)()


def complete_override(args: list[str], incomplete: str) -> list[str]:
    """`madpo train`'s overrides: `algo=ha` -> `algo=happo`, `train.n_` -> `train.n_envs=`.

    After a comma (`algo=happo,m`, a -m sweep) the value after it is completed.
    """
    try:
        key, sep, value = incomplete.partition("=")
        if sep:
            head, comma, last = value.rpartition(",")
            prefix = f"{key}={head}{comma}"
            return [prefix + name for name in _values_of(key) if name.startswith(last)]
        groups = [f"{group}=" for group in GROUPS]
        keys = [f"{k}=" for k in config_keys(args) if k not in SELECTORS]
        names = list(dict.fromkeys([*groups, *keys]))
        return [name for name in names if name.startswith(incomplete)]
    except Exception:  # noqa: BLE001 -- completion never prints a traceback into the shell
        return []


def _matching(names: list[str], incomplete: str) -> list[str]:
    return [name for name in names if name.startswith(incomplete)]


def complete_algorithm(incomplete: str) -> list[str]:
    try:
        return _matching(algorithm_names(), incomplete)
    except Exception:  # noqa: BLE001
        return []


def complete_scenario(incomplete: str) -> list[str]:
    try:
        return _matching(scenario_names(), incomplete)
    except Exception:  # noqa: BLE001
        return []


def complete_budget(incomplete: str) -> list[str]:
    try:
        return _matching(budget_names(), incomplete)
    except Exception:  # noqa: BLE001
        return []


def complete_sweep_file(incomplete: str) -> list[str]:
    """`madpo sweep`'s file: the sweep files in ./sweeps, also by bare name (`sm` -> sweeps/smoke.yaml)."""
    try:
        files = sweep_files()
        return [f for f in files if f.startswith(incomplete) or Path(f).stem.startswith(incomplete)]
    except Exception:  # noqa: BLE001
        return []


def complete_sweep_name(incomplete: str) -> list[str]:
    """`madpo status` and `madpo report`'s sweep: the sweeps under ./results."""
    try:
        return _matching(sweep_names(), incomplete)
    except Exception:  # noqa: BLE001
        return []
