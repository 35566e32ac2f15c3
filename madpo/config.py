"""Compose and validate a run's config from the Hydra tree in madpo/conf.

`compose_config(overrides)` is the one way a config is made, by `madpo train`, by sweeps and by
tests, so every path gets the same defaults and the same one-line errors for bad input.
"""

from __future__ import annotations

import copy
import difflib
import re
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf

from madpo import plugins
from madpo.algos.settings import settings_of
from madpo.checks import (
    COUNT,
    LARGE_SIZES,
    MAX_ROLLOUT,
    NONNEGATIVE,
    POSITIVE,
    SEED,
    UNIT,
    Bound,
    ConfigError,
    require,
    require_size,
    shown,
)
from madpo.envs.catalog import ACTION_MAPS, OBS_MODES, ScenarioError, check_scenario, family_of
from madpo.options import STD_MODES

CONF_DIR = Path(__file__).parent / "conf"

# Each value has one key. These were second names of a value, each with the key that holds it: a config
# written before has both (config.yaml read train.n_envs from env.n_envs, eval.interval from
# budget.eval_interval). upgrade_resolved drops the second name, an override of it is refused naming the
# key to set, and a group file that still sets it (a plugin's older scenario or budget file) gives its
# value to the key.
MOVED_KEYS: dict[str, str] = {
    "env.n_envs": "train.n_envs",
    "env.rollout_steps": "train.rollout_steps",
    "env.hidden": "train.hidden",
    "env.actor_lr": "train.actor_lr",
    "env.critic_lr": "train.critic_lr",
    "env.clip": "train.clip",
    "budget.eval_interval": "eval.interval",
    "budget.eval_episodes": "eval.episodes",
    "budget.checkpoint_every": "log.checkpoint_every",
}
# Keys nothing read, and why they are gone; dropped like MOVED_KEYS' old names, refused as overrides.
RETIRED_KEYS: dict[str, str] = {
    "train.activation": "the networks are ReLU MLPs, madpo/nets.py; no key changes that",
    "env.suite": "a scenario's suite is its family's, madpo/envs/catalog.py, and `madpo envs` lists it",
}


def config_dirs() -> list[Path]:
    """Where config groups are found: madpo/conf, then the directories plugins add (madpo/plugins.py)."""
    try:
        return [CONF_DIR, *plugins.config_dirs()]
    except plugins.PluginError as exc:
        raise ConfigError(str(exc)) from None


def group_options(group: str) -> list[str]:
    """The choices of config group `group` (algo, budget, preset, env, ...) in every config directory."""
    return sorted({p.stem for root in config_dirs() for p in (root / group).glob("*.yaml")})


def algorithms() -> list[str]:
    return group_options("algo")


def budgets() -> list[str]:
    return group_options("budget")


def presets() -> list[str]:
    return group_options("preset")


def _compose(overrides: list[str]) -> DictConfig:
    """Hydra's composition of the root config, searching the plugins' config directories too."""
    extra = config_dirs()[1:]
    search = [f"hydra.searchpath=[{','.join(repr(d.as_uri()) for d in extra)}]"] if extra else []
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return compose(config_name="config", overrides=search + overrides)
    finally:
        GlobalHydra.instance().clear()


def _group_choice(overrides: list[str], group: str) -> str | None:
    choice = None
    for item in overrides:
        key, sep, value = item.partition("=")
        if sep and key.lstrip("+~") == group:
            choice = value.strip().strip("'\"")
    return choice


def _check_choices(overrides: list[str]) -> None:
    env = _group_choice(overrides, "env")
    if env is not None:
        try:
            check_scenario(env)
        except ScenarioError as exc:
            raise ConfigError(str(exc)) from None
    algo = _group_choice(overrides, "algo")
    if algo is not None and algo not in algorithms():
        raise ConfigError(f"unknown algorithm {algo!r}; valid algorithms: {', '.join(algorithms())}")
    budget = _group_choice(overrides, "budget")
    if budget is not None and budget not in budgets():
        raise ConfigError(f"unknown budget {budget!r}; valid budgets: {', '.join(budgets())}")
    preset = _group_choice(overrides, "preset")
    if preset is not None and preset not in presets():
        raise ConfigError(f"unknown preset {preset!r}; valid presets: {', '.join(presets())}")


def _check_override_syntax(overrides: list[str]) -> None:
    """Only `key=value`: `~key` would delete a key the trainer needs, `+key=value` add one it ignores."""
    for item in overrides:
        if not isinstance(item, str):
            raise ConfigError(f"override {item!r}: must be a string key=value")
        if item.startswith("~"):
            raise ConfigError(
                f"override {item!r}: deleting a config key (~) is not supported; set it to a value"
            )
        if item.startswith("+"):
            raise ConfigError(
                f"override {item!r}: adding a config key (+) is not supported; "
                "only keys of the config tree can be set (key=value)"
            )
        if "=" not in item:
            raise ConfigError(f"override {item!r}: must be key=value")


def _check_removed_keys(overrides: list[str]) -> None:
    """An override of a key that moved or was retired: one line naming the key to set instead."""
    for item in overrides:
        key, _, value = item.partition("=")
        if key in MOVED_KEYS:
            new = MOVED_KEYS[key]
            raise ConfigError(f"unknown config key {key!r}: its value's one key is {new}; set {new}={value}")
        if key in RETIRED_KEYS:
            raise ConfigError(f"unknown config key {key!r}: removed ({RETIRED_KEYS[key]})")


def _one_line(exc: Exception) -> str:
    text = " ".join(str(exc).split())
    # Hydra appends a hint about HYDRA_FULL_ERROR that does not help here.
    return text.split(" Set the environment variable HYDRA_FULL_ERROR")[0]


def _override_error(exc: Exception, overrides: list[str]) -> str:
    text = _one_line(exc)
    match = re.match(r"Could not override '([^']+)'", text)
    if match:
        key = match.group(1)
        known = _known_keys(overrides)
        close = difflib.get_close_matches(key, known, n=3)
        hint = f"; did you mean {' or '.join(close)}?" if close else ""
        return f"unknown config key {key!r} (not in the config tree for these choices){hint}"
    return f"bad override: {text}"


def _known_keys(overrides: list[str]) -> list[str]:
    groups = [o for o in overrides if o.split("=")[0] in ("algo", "env", "budget", "preset")]
    cfg = _compose(groups)
    keys: list[str] = []

    def walk(node: Any, prefix: str) -> None:
        for k, v in node.items():
            keys.append(prefix + str(k))
            if isinstance(v, DictConfig):
                walk(v, f"{prefix}{k}.")

    walk(cfg, "")
    return keys


def compose_config(overrides: list[str] | tuple[str, ...] = ()) -> DictConfig:
    """Compose the root config with Hydra override strings, resolve it, and validate it.

    Returns a read-only, fully resolved DictConfig. Raises ConfigError for any bad input.
    """
    overrides = list(overrides)
    _check_override_syntax(overrides)
    _check_removed_keys(overrides)
    config_dirs()  # loads the plugins, whose scenarios, algorithms and config groups the checks know
    _check_choices(overrides)
    try:
        cfg = _compose(overrides)
    except Exception as exc:  # Hydra raises several exception types for bad overrides
        raise ConfigError(_override_error(exc, overrides)) from None
    composed = OmegaConf.to_container(cfg, resolve=False)
    _move_older_group_keys(composed)
    try:
        resolved = OmegaConf.to_container(OmegaConf.create(composed), resolve=True, throw_on_missing=True)
    except Exception as exc:
        raise ConfigError(f"cannot resolve config: {_one_line(exc)}") from None
    cfg = OmegaConf.create(resolved)
    validate(cfg)
    OmegaConf.set_readonly(cfg, True)
    OmegaConf.set_struct(cfg, True)
    return cfg


def _pop(data: dict[str, Any], key: str) -> tuple[bool, Any]:
    """Remove dotted `key` from nested dicts; (whether it was there, its value)."""
    group, _, name = key.partition(".")
    node = data.get(group)
    if not isinstance(node, dict) or name not in node:
        return False, None
    return True, node.pop(name)


def _move_older_group_keys(composed: dict[str, Any]) -> None:
    """A group file written for the older layout (a plugin's env/<scenario>.yaml with n_envs, hidden, ...
    under env, or a budget with eval_interval) gives each value to its key, unless that key has one."""
    for old, new in MOVED_KEYS.items():
        found, value = _pop(composed, old)
        group, _, name = new.partition(".")
        if found and composed.get(group, {}).get(name) == MISSING:
            composed[group][name] = value
    for old in RETIRED_KEYS:
        _pop(composed, old)


# Every numeric key of every composed config, with its type and range. validate() refuses a numeric key
# that is missing here (tests compose every algorithm x scenario x preset), so a new key cannot slip
# through unchecked. Sizes and counts are >= 1; rates, widths and times are finite and > 0 or >= 0.
BOUNDS: dict[str, Bound] = {
    "seed": SEED,
    "torch_threads": COUNT,
    "budget.total_steps": COUNT,
    "log.checkpoint_every": COUNT,
    "log.flush_seconds": NONNEGATIVE,
    "log.keep_checkpoints": Bound(integer=True, low=0),  # 0: keep no policy snapshots
    "eval.interval": Bound(integer=True, low=0),  # 0: no evaluation
    "eval.episodes": COUNT,
    "eval.n_envs": COUNT,
    **{
        f"train.{key}": COUNT
        for key in (
            "n_envs",
            "rollout_steps",
            "ppo_epochs",
            "num_minibatches",
            "critic_epochs",
            "critic_num_minibatches",
        )
    },
    **{
        f"train.{key}": POSITIVE
        for key in (
            "actor_lr",
            "critic_lr",
            "clip",
            "max_grad_norm",
            "huber_delta",
            "opti_eps",
            "final_gain",
            "init_std",
            "std_x_coef",
            "std_y_coef",
        )
    },
    "train.gamma": UNIT,
    "train.gae_lambda": UNIT,
    "env.max_episode_steps": COUNT,
    "env.paper_steps": COUNT,
    "env.agent_obsk": Bound(integer=True, low=0),
}
SWITCHES = ("train.layer_norm", "train.obs_standardize", "train.value_norm")
LAYER_SIZES = ("train.hidden",)  # lists of layer widths: non-empty, each a count


def _leaves(node: Any, prefix: str = "") -> list[tuple[str, Any]]:
    found: list[tuple[str, Any]] = []
    for key, value in node.items():
        path = f"{prefix}{key}"
        if isinstance(value, DictConfig):
            found += _leaves(value, path + ".")
        else:
            found.append((path, value))
    return found


def validate(cfg: DictConfig) -> None:
    """Check value ranges and types that Hydra's composition cannot; every numeric key has a Bound (the
    algo group's keys in the algorithm's settings)."""
    for key, value in _leaves(cfg):
        if key.startswith("algo."):
            continue  # the algorithm's settings check its own keys, below
        if key.startswith("env.kwargs."):
            continue  # env=pettingzoo: the factory's own keyword arguments, which it checks
        bound = BOUNDS.get(key)
        if bound is not None:
            require(bound.admits(value), key, value, bound.what)
        elif key in SWITCHES:
            require(isinstance(value, bool), key, value, "must be true or false")
        elif key in LAYER_SIZES:
            sizes = list(value) if isinstance(value, ListConfig) else None
            ok = bool(sizes) and all(COUNT.admits(size) for size in sizes)
            require(
                ok, key, sizes if sizes is not None else value, "must be a non-empty list of integers >= 1"
            )
        elif is_number(value):
            raise ConfigError(
                f"{key}={value!r}: no range is declared for this numeric key (madpo.config.BOUNDS)"
            )
    algo = cfg.algo
    require(algo.name in algorithms(), "algo.name", algo.name, f"must be one of {', '.join(algorithms())}")
    settings_of(algo.name).check(algo)  # each algorithm owns its keys (madpo/algos/settings.py)
    _check_sizes(cfg)
    try:
        check_scenario(cfg.env.name)
    except ScenarioError as exc:
        raise ConfigError(str(exc)) from None
    require(
        cfg.env.obs_mode in OBS_MODES,
        "env.obs_mode",
        cfg.env.obs_mode,
        f"must be one of {', '.join(OBS_MODES)}",
    )
    for key, choices in (("std", STD_MODES), ("action_map", ACTION_MAPS)):
        value = cfg.train[key]
        require(value in choices, f"train.{key}", value, f"must be one of {', '.join(choices)}")


def _check_sizes(cfg: DictConfig) -> None:
    """Sizes that allocate stay under madpo.checks.LARGE_SIZES unless large sizes are allowed."""
    for key, limit in LARGE_SIZES.items():
        found, value = _get(cfg, key)
        if not found:
            continue
        value = list(value) if isinstance(value, ListConfig) else value
        for size in value if isinstance(value, list) else [value]:
            if is_number(size):
                require_size(f"{key}={shown(value)}", size, limit)
    n_envs, rollout = _get(cfg, "train.n_envs")[1], _get(cfg, "train.rollout_steps")[1]
    if is_number(n_envs) and is_number(rollout):
        require_size(
            f"train.n_envs x train.rollout_steps = {n_envs} x {rollout}",
            n_envs * rollout,
            MAX_ROLLOUT,
            "transitions per iteration, more than",
        )


def _get(cfg: DictConfig, key: str) -> tuple[bool, Any]:
    node: Any = cfg
    for part in key.split("."):
        if not isinstance(node, DictConfig) or part not in node:
            return False, None
        node = node[part]
    return True, node


def is_number(value: Any) -> bool:
    """An int or a float, not a bool (which Python counts as an int)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def to_yaml(cfg: DictConfig) -> str:
    return OmegaConf.to_yaml(cfg, sort_keys=True)


# Keys added to MADPO's settings after runs were made, with the values that reproduce those runs. The
# effect measurement does not change training, so an older run is adopted with it as configured today.
MADPO_ADDED_KEYS: dict[str, Any] = {
    "state_sigma": None,
    "action_sigma": None,
    "incentive_coef": 1.0,
    "incentive_target": None,
    "preceding_samples": "fresh",
    "effect_every": 25,
}


def upgrade_resolved(data: dict[str, Any]) -> dict[str, Any]:
    """A resolved config written under an older layout of the tree, in today's layout: the same run.

    Each step is a change of the tree's layout (a key moved between its files, a second name or an unread
    key dropped, a key added with the value that leaves a run as it was), changing a config's text (and
    with it a sweep cell's id and a checkpoint's identity) but no value the trainer reads. Reading old
    configs through this lets a resumed sweep adopt its cells and a checkpoint match its run
    (harness/sweep/plan.py).
    """
    upgraded = copy.deepcopy(data)
    env = upgraded.get("env")
    if isinstance(env, dict):
        # MADPO's lambda and sigma moved from env/<scenario>.yaml to paper_table/madpo/<scenario>.yaml; an
        # older config also holds them as env.lam and env.sigma, which nothing reads (algo.lam and
        # algo.sigma hold the resolved values).
        env.pop("lam", None)
        env.pop("sigma", None)
    algo = upgraded.get("algo")
    if isinstance(algo, dict) and algo.get("name") == "madpo":
        # MADPO's knobs beyond the paper were added with defaults that leave a run as it was
        for key, default in MADPO_ADDED_KEYS.items():
            algo.setdefault(key, default)
    # One key per value: the second names (env.n_envs beside train.n_envs, budget.eval_interval beside
    # eval.interval, ...; MOVED_KEYS) and the keys nothing read (train.activation, env.suite) are dropped.
    # The key kept holds the value the trainer read, also where an override had set it apart.
    for old in (*MOVED_KEYS, *RETIRED_KEYS):
        _pop(upgraded, old)
    # env.agent_obsk is a key of the scenarios whose observations have neighbourhoods (MaMuJoCo's) only;
    # the others' configs carried it unread.
    if isinstance(env, dict) and "agent_obsk" in env and not _has_neighbourhoods(env.get("name")):
        env.pop("agent_obsk")
    return upgraded


def _has_neighbourhoods(scenario: Any) -> bool:
    """Whether `scenario`'s family reads env.agent_obsk (True for a name no family knows: leave it be)."""
    try:
        return family_of(str(scenario)).neighbourhoods
    except ScenarioError:
        return True


def upgrade_config(cfg: DictConfig) -> DictConfig:
    """`upgrade_resolved` of a loaded config.yaml; a config already in today's layout comes back equal."""
    return OmegaConf.create(upgrade_resolved(OmegaConf.to_container(cfg, resolve=False)))
