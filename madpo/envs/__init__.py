"""Environments: the paper's scenarios (Multi-Agent MuJoCo, the Bi-DexHands ports) and any a plugin adds, as
batched vector envs. The scenario registry is madpo.envs.catalog."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from madpo import render_backend
from madpo.envs.catalog import ScenarioError, VecEnv, check_scenario, scenario_family

# MuJoCo refuses an unknown MUJOCO_GL at import, rendering or not: only rendering judges it
render_backend.set_aside()

if TYPE_CHECKING:
    from madpo.envs.dexhands import DexHandsVecEnv
    from madpo.envs.vec_env import MaMuJoCoVecEnv, VecStep

__all__ = [
    "DexHandsVecEnv",
    "MaMuJoCoVecEnv",
    "ScenarioError",
    "VecEnv",
    "VecStep",
    "check_scenario",
    "make_vec_env",
    "scenario_family",
]

# The vector envs import MuJoCo and torch (about a second); the names of scenarios (madpo.envs.catalog,
# read by `madpo --help`, `status` and the config checks) must not pay for that, so they load on first use.
_LAZY = {
    "DexHandsVecEnv": "madpo.envs.dexhands",
    "MaMuJoCoVecEnv": "madpo.envs.vec_env",
    "VecStep": "madpo.envs.vec_env",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def make_vec_env(
    name: str,
    n_envs: int = 20,
    obs_mode: str = "global",
    agent_obsk: int = 1,
    seed: int = 0,
    max_episode_steps: int = 1000,
    action_map: str = "clip",
    env_config: Any = None,
) -> VecEnv:
    """`n_envs` copies of scenario `name` (e.g. "HalfCheetah-6x1") stepped together in this process, built by
    the factory of the scenario's family (madpo.envs.catalog).

    obs_mode "global": every agent sees the full state plus a one-hot agent id (the HARL/MADPO setting);
    "local": MaMuJoCo's per-agent observation of joints within `agent_obsk` hops. The same seed gives the
    same trajectories bit for bit. `action_map` (MaMuJoCo; see MaMuJoCoVecEnv._controls): "clip" or
    "affine"; the Bi-DexHands ports clip to [-1, 1] as the originals do, which both names mean there.
    `env_config` is the run's env config group, which a configured family reads (env=pettingzoo: the
    factory and its keyword arguments); the others ignore it.
    Raises ScenarioError (unknown or Isaac Gym scenario, checked first) or
    ValueError (bad argument), each with a one-line message.
    """
    return check_scenario(name).build(
        name,
        n_envs=n_envs,
        obs_mode=obs_mode,
        agent_obsk=agent_obsk,
        seed=seed,
        max_episode_steps=max_episode_steps,
        action_map=action_map,
        env_config=env_config,
    )
