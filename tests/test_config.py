"""The config tree composes for every algorithm and scenario, and bad input fails before any work."""

from __future__ import annotations

import dataclasses
import re

import pytest
from omegaconf import OmegaConf

from madpo.algos.settings import SETTINGS
from madpo.config import BOUNDS, ConfigError, algorithms, compose_config, presets
from madpo.envs.catalog import ISAAC_DEXHANDS_SCENARIOS, MAMUJOCO_SCENARIOS, runnable_scenarios

# Paper Table 2: hidden, actor lr, critic lr, clip, lambda, sigma.
TABLE_2 = {
    "Ant-2x4": ([64, 64], 5e-4, 5e-4, 0.2, 0.5, 1e3),
    "HalfCheetah-3x2": ([64, 64], 5e-4, 5e-4, 0.2, 0.2, 1e3),
    "HalfCheetah-6x1": ([64, 64], 5e-4, 5e-4, 0.2, 0.1, 1e3),
    "Walker2d-6x1": ([256, 256], 1e-3, 1e-3, 0.05, 0.1, 2e3),
    "Humanoid-17x1": ([256, 256], 5e-4, 5e-4, 0.1, 0.5, 1e3),
}


@pytest.mark.parametrize("algo", algorithms())
@pytest.mark.parametrize("env", MAMUJOCO_SCENARIOS)
def test_every_algorithm_composes_on_every_scenario(algo: str, env: str) -> None:
    cfg = compose_config([f"algo={algo}", f"env={env}"])
    assert cfg.algo.name == algo
    assert cfg.env.name == env
    assert cfg.train.n_envs * cfg.train.rollout_steps == 4000  # paper Table 1 batch size


@pytest.mark.parametrize("env", sorted(TABLE_2))
def test_table_2_values_reach_the_resolved_config(env: str) -> None:
    hidden, actor_lr, critic_lr, clip, lam, sigma = TABLE_2[env]
    cfg = compose_config(["algo=madpo", f"env={env}"])
    assert list(cfg.train.hidden) == hidden
    assert (cfg.train.actor_lr, cfg.train.critic_lr, cfg.train.clip) == (actor_lr, critic_lr, clip)
    assert (cfg.algo.lam, cfg.algo.sigma) == (lam, sigma)


def test_table_1_values() -> None:
    cfg = compose_config([])
    assert (cfg.train.gamma, cfg.train.final_gain, cfg.train.ppo_epochs) == (0.99, 0.01, 5)
    assert (cfg.train.n_envs, cfg.train.rollout_steps) == (20, 200)


def test_each_suite_has_its_rollout_shape_and_paper_budget() -> None:
    dexhands = compose_config(["env=MuJoCo-ShadowHandOver", "budget=paper"])
    assert (dexhands.train.n_envs, dexhands.train.rollout_steps) == (128, 75)  # paper Table 3
    assert dexhands.budget.total_steps == 20_000_000  # paper Table 5, Bi-DexHands
    override = compose_config(["env=MuJoCo-ShadowHandOver", "train.n_envs=4"])
    assert override.train.n_envs == 4


def test_overrides_and_budgets() -> None:
    cfg = compose_config(["algo=madpo", "algo.lam=0.3", "budget=paper", "seed=7"])
    assert cfg.algo.lam == 0.3 and cfg.seed == 7
    assert cfg.budget.total_steps == 10_000_000


def test_resolved_config_is_read_only() -> None:
    cfg = compose_config([])
    with pytest.raises(Exception):  # noqa: B017 - omegaconf raises its ReadonlyConfigError
        cfg.seed = 3


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        (["algo=madpo", "algo.lam=1.5"], "algo.lam=1.5: must be a finite number in [0, 1]"),
        (["algo=madpo", "algo.lam=-0.1"], "algo.lam=-0.1: must be a finite number in [0, 1]"),
        (["algo=madpo", "algo.sigma=0"], "algo.sigma=0: must be a finite number > 0"),
        (["algo=madpo", "algo.sigma=-5"], "algo.sigma=-5: must be a finite number > 0"),
        (["algo=madpo", "algo.incentive=foo"], "algo.incentive='foo': must be one of"),
        (["algo=happo", "algo.order=backwards"], "algo.order='backwards': must be one of"),
        (["algo=nope"], "unknown algorithm 'nope'; valid algorithms: a2po, happo"),
        (["env=Hopper-3x1"], "unknown scenario 'Hopper-3x1'; valid scenarios: Ant-2x4"),
        (["budget=huge"], "unknown budget 'huge'"),
        (["algo=madpo", "algo.lamm=0.2"], "unknown config key 'algo.lamm'"),
        (["train.gama=0.9"], "did you mean train.gamma"),
        (["train.n_envs=abc"], "train.n_envs='abc': must be an integer >= 1"),
        (["train.gamma=1.5"], "train.gamma=1.5: must be a finite number in [0, 1]"),
        (["env.obs_mode=partial"], "env.obs_mode='partial': must be one of global, local"),
        (["seed"], "override 'seed': must be key=value"),
        # values inside their type but outside what a run can use: refused at validation, not at run time
        (["seed=-5"], "seed=-5: must be an integer in [0, 4294967295]"),
        (["seed=12345678901234567890"], "seed=12345678901234567890: must be an integer in [0, 4294967295]"),
        (["train.actor_lr=inf"], "train.actor_lr=inf: must be a finite number > 0"),
        (["train.opti_eps=nan"], "train.opti_eps=nan: must be a finite number > 0"),
        (["train.huber_delta=nan"], "train.huber_delta=nan: must be a finite number > 0"),
        (["train.huber_delta=-1"], "train.huber_delta=-1: must be a finite number > 0"),
        (["log.flush_seconds=nan"], "log.flush_seconds=nan: must be a finite number >= 0"),
        (["log.flush_seconds=-1"], "log.flush_seconds=-1: must be a finite number >= 0"),
        (["log.checkpoint_every=0"], "log.checkpoint_every=0: must be an integer >= 1"),
        (["train.hidden=[]"], "train.hidden=[]: must be a non-empty list of integers >= 1"),
        (["train.hidden=[0]"], "train.hidden=[0]: must be a non-empty list of integers >= 1"),
        (["torch_threads=0"], "torch_threads=0: must be an integer >= 1"),
        (["algo=madpo", "algo.sigma=inf"], "algo.sigma=inf: must be a finite number > 0"),
        (["~train.clip"], "override '~train.clip': deleting a config key (~) is not supported"),
        (["+train.foo=1"], "override '+train.foo=1': adding a config key (+) is not supported"),
    ],
)
def test_bad_input_gives_one_line_error(overrides: list[str], expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        compose_config(overrides)
    message = str(info.value)
    assert expected in message
    assert "\n" not in message


@pytest.mark.parametrize("env", ISAAC_DEXHANDS_SCENARIOS)
def test_isaac_gym_scenarios_stop_with_a_clear_message(env: str) -> None:
    with pytest.raises(ConfigError, match="needs Isaac Gym and Bi-DexHands.*HalfCheetah-6x1"):
        compose_config([f"env={env}"])


def _numeric_leaves(node: object, prefix: str = "") -> set[str]:
    keys: set[str] = set()
    for key, value in node.items():  # type: ignore[attr-defined]
        if isinstance(value, dict):
            keys |= _numeric_leaves(value, f"{prefix}{key}.")
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            keys.add(f"{prefix}{key}")
    return keys


def test_every_numeric_key_of_every_composition_has_a_declared_range() -> None:
    """validate() refuses numeric keys without a Bound, so this pins that no shipped config has one,
    and that BOUNDS names no key the configs have lost."""
    seen: set[str] = set()
    for algo in algorithms():
        for env in runnable_scenarios():
            for preset in presets():
                cfg = compose_config([f"algo={algo}", f"env={env}", f"preset={preset}"])
                seen |= _numeric_leaves(OmegaConf.to_container(cfg))
    declared = set(BOUNDS).union(*(cls.numeric_keys() for cls in SETTINGS.values()))
    # numeric settings that may be null (e.g. MADPO's state_sigma: null means sigma) are null in every
    # shipped config, so they are declared without being seen as numbers
    nullable = {
        f"algo.{f.name}"
        for cls in SETTINGS.values()
        for f in dataclasses.fields(cls)
        if f.metadata.get("optional")
    }
    assert seen - declared == set()
    assert declared - seen == nullable


def test_each_algorithm_owns_exactly_the_keys_of_its_config_group() -> None:
    """Every algo group composes to the keys its settings class declares, and each class checks its own."""
    assert sorted(SETTINGS) == algorithms()
    for algo in algorithms():
        cfg = compose_config([f"algo={algo}"])
        assert set(cfg.algo) - {"name"} == {f.name for f in dataclasses.fields(SETTINGS[algo])}, algo
    # a2po's extra order is its own: the other sequential algorithms refuse it
    assert compose_config(["algo=a2po", "algo.order=semi_greedy"]).algo.order == "semi_greedy"
    refused = "algo.order='semi_greedy': must be one of random, default"
    with pytest.raises(ConfigError, match=re.escape(refused)):
        compose_config(["algo=happo", "algo.order=semi_greedy"])
    with pytest.raises(ConfigError, match=re.escape("algo.kl_threshold=0: must be a finite number > 0")):
        compose_config(["algo=hatrpo", "algo.kl_threshold=0"])
