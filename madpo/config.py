"""Compose and validate a run's config from the Hydra tree in madpo/conf.

`compose_config(overrides)` is the one way a config is made, by `madpo train`, by sweeps and by
tests, so every path gets the same defaults and the same one-line errors for bad input.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, ListConfig, OmegaConf

from madpo.envs.catalog import ACTION_MAPS, OBS_MODES, ScenarioError, check_scenario
from madpo.options import STD_MODES

CONF_DIR = Path(__file__).parent / "conf"

ORDERS = ("random", "default", "specialization")
INCENTIVES = ("cs", "kl", "entropy", "none")
KERNEL_ACTIONS = ("executed", "raw")  # MADPO: what its action kernels compare
ACTIVATIONS = ("relu",)  # the networks are ReLU MLPs (madpo/nets.py)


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
    _check_override_syntax(overrides)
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


@dataclass(frozen=True)
class Bound:
    """The type and range a numeric config key must have; `what` is the message when it does not."""

    integer: bool
    low: float | None = None
    high: float | None = None
    open_low: bool = False  # low itself is excluded
    open_high: bool = False

    def admits(self, value: Any) -> bool:
        if isinstance(value, bool) or not isinstance(value, int if self.integer else (int, float)):
            return False
        if not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.open_low else value < self.low):
            return False
        return self.high is None or (value < self.high if self.open_high else value <= self.high)

    @property
    def what(self) -> str:
        kind = "an integer" if self.integer else "a finite number"
        if self.low is not None and self.high is not None:
            left, right = "(" if self.open_low else "[", ")" if self.open_high else "]"
            return f"must be {kind} in {left}{_num(self.low)}, {_num(self.high)}{right}"
        if self.low is not None:
            return f"must be {kind} {'>' if self.open_low else '>='} {_num(self.low)}"
        return f"must be {kind}"


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


COUNT = Bound(integer=True, low=1)
POSITIVE = Bound(integer=False, low=0, open_low=True)
NONNEGATIVE = Bound(integer=False, low=0)
UNIT = Bound(integer=False, low=0, high=1)
OPEN_UNIT = Bound(integer=False, low=0, high=1, open_low=True, open_high=True)
SEED = Bound(integer=True, low=0, high=2**32 - 1)  # what NumPy's and MuJoCo's seeding accept

# Every numeric key of every composed config, with its type and range. validate() refuses a numeric key
# that is missing here (tests compose every algorithm x scenario x preset), so a new key cannot slip
# through unchecked. Sizes and counts are >= 1; rates, widths and times are finite and > 0 or >= 0.
BOUNDS: dict[str, Bound] = {
    "seed": SEED,
    "torch_threads": COUNT,
    "budget.total_steps": COUNT,
    "budget.checkpoint_every": COUNT,
    "log.checkpoint_every": COUNT,
    "log.flush_seconds": NONNEGATIVE,
    "log.keep_checkpoints": Bound(integer=True, low=0),  # 0: keep no policy snapshots
    "budget.eval_interval": Bound(integer=True, low=0),  # 0: no evaluation
    "budget.eval_episodes": COUNT,
    "eval.interval": Bound(integer=True, low=0),
    "eval.episodes": COUNT,
    "eval.n_envs": COUNT,
    **{f"{group}.{key}": COUNT for group in ("train", "env") for key in ("n_envs", "rollout_steps")},
    **{
        f"train.{key}": COUNT
        for key in ("ppo_epochs", "num_minibatches", "critic_epochs", "critic_num_minibatches")
    },
    **{f"{group}.{key}": POSITIVE for group in ("train", "env") for key in ("actor_lr", "critic_lr", "clip")},
    **{
        f"train.{key}": POSITIVE
        for key in (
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
    "env.lam": UNIT,
    "env.sigma": POSITIVE,
    "algo.lam": UNIT,
    "algo.sigma": POSITIVE,
    "algo.entropy_coef": NONNEGATIVE,
    "algo.div_coef": POSITIVE,
    "algo.runaway_factor": POSITIVE,
    "algo.divergence_samples": Bound(integer=True, low=2),  # a kernel estimate needs two samples
    "algo.kl_threshold": POSITIVE,
    "algo.cg_damping": POSITIVE,
    "algo.trace_clip": POSITIVE,
    "algo.cg_iters": COUNT,
    "algo.line_search_steps": COUNT,
    "algo.line_search_accept_ratio": UNIT,
    "algo.adaptive_clip_weight": UNIT,
    "algo.backtrack_coef": OPEN_UNIT,
    "algo.preceding_clip_ratio": OPEN_UNIT,
}
SWITCHES = ("train.layer_norm", "train.obs_standardize", "train.value_norm")
LAYER_SIZES = ("train.hidden", "env.hidden")  # lists of layer widths: non-empty, each a count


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
    """Check value ranges and types that Hydra's composition cannot; every numeric key has a Bound."""
    for key, value in _leaves(cfg):
        bound = BOUNDS.get(key)
        if bound is not None:
            _require(bound.admits(value), key, value, bound.what)
        elif key in SWITCHES:
            _require(isinstance(value, bool), key, value, "must be true or false")
        elif key in LAYER_SIZES:
            sizes = list(value) if isinstance(value, ListConfig) else None
            ok = bool(sizes) and all(COUNT.admits(size) for size in sizes)
            _require(
                ok, key, sizes if sizes is not None else value, "must be a non-empty list of integers >= 1"
            )
        elif is_number(value):
            raise ConfigError(
                f"{key}={value!r}: no range is declared for this numeric key (madpo.config.BOUNDS)"
            )
    algo = cfg.algo
    _require(algo.name in algorithms(), "algo.name", algo.name, f"must be one of {', '.join(algorithms())}")
    if "order" in algo:
        orders = (*ORDERS, "semi_greedy") if algo.name == "a2po" else ORDERS
        _require(algo.order in orders, "algo.order", algo.order, f"must be one of {', '.join(orders)}")
    if "kernel_actions" in algo:
        choices = ", ".join(KERNEL_ACTIONS)
        _require(
            algo.kernel_actions in KERNEL_ACTIONS,
            "algo.kernel_actions",
            algo.kernel_actions,
            f"must be one of {choices}",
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
    for key, choices in (("std", STD_MODES), ("action_map", ACTION_MAPS), ("activation", ACTIVATIONS)):
        value = cfg.train[key]
        _require(value in choices, f"train.{key}", value, f"must be one of {', '.join(choices)}")


def is_number(value: Any) -> bool:
    """An int or a float, not a bool (which Python counts as an int)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def to_yaml(cfg: DictConfig) -> str:
    return OmegaConf.to_yaml(cfg, sort_keys=True)
