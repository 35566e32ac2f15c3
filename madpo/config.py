"""Compose and validate a run's config from the Hydra tree in madpo/conf.

`compose_config(overrides)` is the one way a config is made, by `madpo train`, by sweeps and by
tests, so every path gets the same defaults and the same one-line errors for bad input.
"""

from __future__ import annotations

import difflib
import re
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, OmegaConf

from madpo.envs.catalog import ScenarioError, check_scenario
from madpo.envs.scenarios import ACTION_MAPS
from madpo.options import STD_MODES

CONF_DIR = Path(__file__).parent / "conf"

ORDERS = ("random", "default", "specialization")
INCENTIVES = ("cs", "kl", "entropy", "none")
KERNEL_ACTIONS = ("executed", "raw")  # MADPO: what its action kernels compare
OBS_MODES = ("global", "local")


class ConfigError(ValueError):
    """Bad config input; the message is one line naming the key and what is wrong."""


def algorithms() -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / "algo").glob("*.yaml"))


def budgets() -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / "budget").glob("*.yaml"))


def presets() -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / "preset").glob("*.yaml"))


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
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="config", overrides=groups)
    finally:
        GlobalHydra.instance().clear()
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
    _check_choices(overrides)
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="config", overrides=overrides)
    except Exception as exc:  # Hydra raises several exception types for bad overrides
        raise ConfigError(_override_error(exc, overrides)) from None
    finally:
        GlobalHydra.instance().clear()
    try:
        resolved = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    except Exception as exc:
        raise ConfigError(f"cannot resolve config: {_one_line(exc)}") from None
    cfg = OmegaConf.create(resolved)
    validate(cfg)
    OmegaConf.set_readonly(cfg, True)
    OmegaConf.set_struct(cfg, True)
    return cfg


def _require(cond: bool, key: str, value: Any, what: str) -> None:
    if not cond:
        raise ConfigError(f"{key}={value!r}: {what}")


def validate(cfg: DictConfig) -> None:
    """Check value ranges and types that Hydra's composition cannot."""
    algo = cfg.algo
    _require(algo.name in algorithms(), "algo.name", algo.name, f"must be one of {', '.join(algorithms())}")
    if "order" in algo:
        orders = (*ORDERS, "semi_greedy") if algo.name == "a2po" else ORDERS
        _require(algo.order in orders, "algo.order", algo.order, f"must be one of {', '.join(orders)}")
    # HATRPO / A2PO step sizes and counts (present only in those algorithms' configs)
    for key in ("kl_threshold", "cg_damping", "trace_clip"):
        if key in algo:
            _require(_is_number(algo[key]) and algo[key] > 0, f"algo.{key}", algo[key], "must be > 0")
    for key in ("cg_iters", "line_search_steps"):
        if key in algo:
            value = algo[key]
            _require(isinstance(value, int) and value > 0, f"algo.{key}", value, "must be a positive integer")
    for key in ("line_search_accept_ratio", "adaptive_clip_weight"):
        if key in algo:
            _require(
                _is_number(algo[key]) and 0 <= algo[key] <= 1, f"algo.{key}", algo[key], "must be in [0, 1]"
            )
    for key in ("backtrack_coef", "preceding_clip_ratio"):
        if key in algo:
            _require(
                _is_number(algo[key]) and 0 < algo[key] < 1, f"algo.{key}", algo[key], "must be in (0, 1)"
            )
    if "lam" in algo:
        _require(_is_number(algo.lam) and 0.0 <= algo.lam <= 1.0, "algo.lam", algo.lam, "must be in [0, 1]")
    if "sigma" in algo:
        _require(_is_number(algo.sigma) and algo.sigma > 0, "algo.sigma", algo.sigma, "must be > 0")
    if "kernel_actions" in algo:
        choices = ", ".join(KERNEL_ACTIONS)
        _require(
            algo.kernel_actions in KERNEL_ACTIONS,
            "algo.kernel_actions",
            algo.kernel_actions,
            f"must be one of {choices}",
        )
    for key in ("div_coef", "runaway_factor"):
        if key in algo:
            _require(_is_number(algo[key]) and algo[key] > 0, f"algo.{key}", algo[key], "must be > 0")
    if "divergence_samples" in algo:
        value = algo.divergence_samples
        ok = isinstance(value, int) and not isinstance(value, bool) and value >= 2
        _require(
            ok, "algo.divergence_samples", value, "must be an integer >= 2 (a kernel estimate needs two)"
        )
    if "incentive" in algo:
        _require(
            algo.incentive in INCENTIVES,
            "algo.incentive",
            algo.incentive,
            f"must be one of {', '.join(INCENTIVES)}",
        )
    try:
        check_scenario(cfg.env.name)
    except ScenarioError as exc:
        raise ConfigError(str(exc)) from None
    _require(
        cfg.env.obs_mode in OBS_MODES,
        "env.obs_mode",
        cfg.env.obs_mode,
        f"must be one of {', '.join(OBS_MODES)}",
    )
    for key in (
        "n_envs",
        "rollout_steps",
        "ppo_epochs",
        "num_minibatches",
        "critic_epochs",
        "critic_num_minibatches",
    ):
        value = cfg.train[key]
        _require(isinstance(value, int) and value > 0, f"train.{key}", value, "must be a positive integer")
    for key in ("actor_lr", "critic_lr", "clip", "max_grad_norm", "init_std", "std_x_coef", "std_y_coef"):
        value = cfg.train[key]
        _require(_is_number(value) and value > 0, f"train.{key}", value, "must be a positive number")
    for key in ("layer_norm", "obs_standardize"):
        value = cfg.train[key]
        _require(isinstance(value, bool), f"train.{key}", value, "must be true or false")
    for key, choices in (("std", STD_MODES), ("action_map", ACTION_MAPS)):
        value = cfg.train[key]
        _require(value in choices, f"train.{key}", value, f"must be one of {', '.join(choices)}")
    for key in ("gamma", "gae_lambda"):
        value = cfg.train[key]
        _require(_is_number(value) and 0.0 <= value <= 1.0, f"train.{key}", value, "must be in [0, 1]")
    _require(
        isinstance(cfg.budget.total_steps, int) and cfg.budget.total_steps > 0,
        "budget.total_steps",
        cfg.budget.total_steps,
        "must be a positive integer",
    )
    _require(isinstance(cfg.seed, int), "seed", cfg.seed, "must be an integer")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def to_yaml(cfg: DictConfig) -> str:
    return OmegaConf.to_yaml(cfg, sort_keys=True)
