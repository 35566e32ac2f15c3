"""The scenario registry: every scenario the project knows, as families, and the checks a typed name goes
through.

A family is the scenarios one vector env builds: its suite (the label `madpo envs` shows), its scenario
names, and its factory, called as madpo.envs.make_vec_env is:

    factory(name, n_envs=, obs_mode=, agent_obsk=, seed=, max_episode_steps=, action_map=)

and returning a vector env (`VecEnv` below). Everything that looks a scenario up reads the families: the
config's checks, `make_vec_env`, `madpo envs` (madpo.envs.info) and the sweep language. Adding a scenario
family is a module that registers it, by decorating its vector env class with `@scenario_family(suite,
names)` or by `register_family(Family(...))`, plus a config group file conf/env/<name>.yaml per scenario;
from outside the package the module is named in MADPO_PLUGINS (madpo/plugins.py), which is loaded on the
first lookup here. The built-in families below name their factories as "module:attribute", imported on
first use, so that the names are known without loading MuJoCo or torch.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

from madpo import plugins

if TYPE_CHECKING:
    import numpy as np

    from madpo.envs.vec_env import VecStep

# Observation modes: MaMuJoCo's global state plus a one-hot agent id, or local neighbourhoods.
OBS_MODES: tuple[str, ...] = ("global", "local")
# How a policy's actions become controls: "clip" to the actuator ranges, or "affine" from [-1, 1] (HARL).
ACTION_MAPS: tuple[str, ...] = ("clip", "affine")


class VecEnv(Protocol):
    """What a family's factory returns: `n_envs` copies of one scenario stepped together.

    Observations are per agent, [n_envs, obs_dims[i]] float32; the state (the critic's input) is
    [n_envs, state_dim]; actions are per agent, [n_envs, act_dims[i]] (every agent's act_dims equal).
    `step` resets the copies whose episode ended (see VecStep). get_state/set_state hold everything needed
    to continue bit for bit (physics, counters, generators): a checkpoint saves it every iteration.
    `model`, `datas` (copy 0 is rendered) and `frame_skip` serve `madpo eval --video` only.
    """

    n_agents: int
    n_envs: int
    obs_dims: list[int]
    act_dims: list[int]
    state_dim: int
    act_low: list[np.ndarray]  # each agent's action box, float32
    act_high: list[np.ndarray]
    default_order: list[int]  # the sequential algorithms' agent orders
    specialization_order: list[int]

    def reset(self, seed: int | None = None) -> tuple[list[np.ndarray], np.ndarray]: ...
    def step(self, actions: list[np.ndarray]) -> VecStep: ...
    def get_state(self) -> dict[str, Any]: ...
    def set_state(self, state: dict[str, Any]) -> None: ...
    def close(self) -> None: ...


class ScenarioError(ValueError):
    """A scenario name that cannot be run here; the message is one line for the user."""


@dataclass(frozen=True)
class Family:
    """Scenarios one vector env builds. `factory` None: known, but not runnable here (`note` says why in
    `madpo envs`, `why` in the error a run of one gets)."""

    suite: str
    scenarios: tuple[str, ...]
    factory: Callable[..., VecEnv] | str | None  # "module:attribute" is imported on first build
    note: str = ""
    why: str = ""
    # The factory builds whatever the run's env config names (env=pettingzoo: env.factory, env.kwargs): it
    # also gets that config group, as `env_config`, and the family has no dims of its own to show.
    configured: bool = False
    # Its observations have agent neighbourhoods (MaMuJoCo's agent_obsk): only then does a scenario's
    # config carry env.agent_obsk, and the factory get it.
    neighbourhoods: bool = False

    @property
    def runnable(self) -> bool:
        return self.factory is not None

    def build(self, name: str, env_config: Any = None, **arguments: Any) -> VecEnv:
        """Scenario `name` (one of this family's) built by the factory with make_vec_env's arguments (and
        `env_config`, the run's env group, for a configured family)."""
        factory = self.factory
        if factory is None:
            raise ScenarioError(f"scenario {name!r} cannot run here: {self.why or self.note}")
        if isinstance(factory, str):
            module, _, attribute = factory.partition(":")
            factory = getattr(importlib.import_module(module), attribute)
        if self.configured:
            arguments["env_config"] = env_config
        return factory(name, **arguments)


_FAMILIES: list[Family] = []
_BY_NAME: dict[str, Family] = {}


# A scenario name is one path component and one field of a cell id (<algo>_<env>_s<seed>_<hash>): no "_".
SCENARIO_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9.+-]*")


def _usable_name(name: object) -> bool:
    """Whether `name` can be a scenario's name: in run directories, cell ids and `env=NAME` overrides
    (where Hydra would read true, null, nan, inf or a number as a value, not a name)."""
    if not isinstance(name, str) or not SCENARIO_NAME_RE.fullmatch(name):
        return False
    if name.lower() in ("true", "false", "null", "nan", "inf"):
        return False
    try:
        float(name)
    except ValueError:
        return True
    return False


def register_family(family: Family) -> Family:
    """Make `family`'s scenarios known (after those already registered); refuses a name known already, and
    one that is not letters, digits, '.', '+' and '-' (a name is part of run directories and cell ids)."""
    names = tuple(family.scenarios)
    bad = [name for name in names if not _usable_name(name)]
    if bad:
        raise ValueError(
            f"family {family.suite!r}: scenario names are letters, digits, '.', '+' and '-', "
            f"starting with a letter or digit, and not a value such as true, null or 1e3; got "
            f"{', '.join(map(repr, bad))}"
        )
    taken = [name for name in names if name in _BY_NAME]
    if taken or len(set(names)) != len(names) or not names:
        raise ValueError(f"family {family.suite!r}: scenario names must be new and distinct, got {names}")
    _FAMILIES.append(family)
    _BY_NAME.update(dict.fromkeys(names, family))
    return family


T = TypeVar("T")


def scenario_family(suite: str, scenarios: tuple[str, ...] | list[str]) -> Callable[[T], T]:
    """Decorator of a vector env class (or factory function): it builds these scenarios."""

    def register(factory: T) -> T:
        register_family(Family(suite, tuple(scenarios), factory))
        return factory

    return register


# The paper's Table 2 (Multi-Agent MuJoCo), in the paper's order.
MAMUJOCO = register_family(
    Family(
        "mamujoco",
        (
            "Ant-2x4",
            "Ant-4x2",
            "Ant-8x1",
            "HalfCheetah-2x3",
            "HalfCheetah-3x2",
            "HalfCheetah-6x1",
            "Walker2d-2x3",
            "Walker2d-3x2",
            "Walker2d-6x1",
            "Humanoid-17x1",
        ),
        "madpo.envs.vec_env:MaMuJoCoVecEnv",
        neighbourhoods=True,
    )
)

# MuJoCo ports of Bi-DexHands tasks (madpo/envs/dexhands, one module per kind of task holds their specs).
MUJOCO_DEXHANDS = register_family(
    Family(
        "mujoco-dexhands",
        (
            "MuJoCo-ShadowHandOver",
            "MuJoCo-ShadowHandCatchUnderarm",
            "MuJoCo-ShadowHandCatchAbreast",
            "MuJoCo-ShadowHandDoorOpenInward",
            "MuJoCo-ShadowHandDoorOpenOutward",
            "MuJoCo-ShadowHandDoorCloseInward",
            "MuJoCo-ShadowHandDoorCloseOutward",
            "MuJoCo-ShadowHandBlockStack",
            "MuJoCo-ShadowHandPen",
            "MuJoCo-ShadowHandCatchOver2Underarm",
        ),
        "madpo.envs.dexhands:DexHandsVecEnv",
    )
)

# The paper's Table 4 (Bi-DexHands on Isaac Gym): known, but not runnable here.
ISAAC_DEXHANDS = register_family(
    Family(
        "isaac-dexhands",
        (
            "ShadowHandBlockStack",
            "ShadowHandOver",
            "ShadowHandPen",
            "ShadowHandDoorCloseInward",
            "ShadowHandDoorOpenInward",
            "ShadowHandCatchOver2Underarm",
            "ShadowHandCatchUnderarm",
            "ShadowHandCatchAbreast",
            "ShadowHandDoorCloseOutward",
            "ShadowHandDoorOpenOutward",
        ),
        None,
        note="needs Isaac Gym",
        why="a Bi-DexHands task that needs Isaac Gym and Bi-DexHands, which cannot be installed from PyPI",
    )
)

# Any PettingZoo ParallelEnv with Box actions, built by the factory its config names
# (madpo/envs/pettingzoo.py).
PETTINGZOO_FACTORY = "madpo.envs.pettingzoo:make_pettingzoo_vec_env"
PETTINGZOO = register_family(
    Family(
        "pettingzoo",
        ("pettingzoo",),
        PETTINGZOO_FACTORY,
        note="any PettingZoo ParallelEnv with Box actions: env.factory=package.module:function",
        configured=True,
    )
)


def pettingzoo_task(*names: str) -> Family:
    """Register named PettingZoo tasks (from a plugin): scenarios built as env=pettingzoo is, from the
    env.factory and env.kwargs that each one's own config group sets (conf/env/<name>.yaml, found through
    madpo.plugins.add_config_dir). Their runs, cell ids, reports and reference scores then carry the task's
    name instead of the one `pettingzoo` every run of env=pettingzoo shares (examples/pettingzoo_task/).
    Here rather than in madpo/envs/pettingzoo.py, so that a plugin registering a task loads nothing more."""
    return register_family(Family("pettingzoo", tuple(names), PETTINGZOO_FACTORY, configured=True))


# The paper's tables by name, for the code that means those (reports, benchmarks, tests).
MAMUJOCO_SCENARIOS: tuple[str, ...] = MAMUJOCO.scenarios
MUJOCO_DEXHANDS_SCENARIOS: tuple[str, ...] = MUJOCO_DEXHANDS.scenarios
ISAAC_DEXHANDS_SCENARIOS: tuple[str, ...] = ISAAC_DEXHANDS.scenarios


_BUILT_IN = len(_FAMILIES)  # the families above; a plugin's come after them


def built_in_scenarios() -> tuple[str, ...]:
    """The package's own runnable scenarios, without any a plugin adds."""
    return tuple(name for family in _FAMILIES[:_BUILT_IN] if family.runnable for name in family.scenarios)


def families() -> tuple[Family, ...]:
    """Every family, built-in ones first, then the plugins' in the order they registered."""
    plugins.load()
    return tuple(_FAMILIES)


def all_scenarios() -> tuple[str, ...]:
    """Every scenario name, runnable here or not, family by family."""
    return tuple(name for family in families() for name in family.scenarios)


def runnable_scenarios() -> tuple[str, ...]:
    return tuple(name for family in families() if family.runnable for name in family.scenarios)


def family_of(name: str) -> Family:
    """The family of scenario `name`, runnable or not; ScenarioError (one line) for a name none has."""
    plugins.load()
    family = _BY_NAME.get(name)
    if family is None:
        raise ScenarioError(f"unknown scenario {name!r}; valid scenarios: {', '.join(runnable_scenarios())}")
    return family


def check_scenario(name: str) -> Family:
    """`name`'s family; ScenarioError with a clear one-line message unless `name` can run on this machine."""
    family = family_of(name)
    if not family.runnable:
        raise ScenarioError(
            f"scenario {name!r} is {family.why}; scenarios that run here: {', '.join(runnable_scenarios())}"
        )
    return family
