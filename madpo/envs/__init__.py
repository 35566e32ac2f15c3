"""Environments: the Multi-Agent MuJoCo scenarios of the paper (Table 2) as batched vector envs."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from madpo.envs.catalog import ACTION_MAPS, ScenarioError, check_scenario

if TYPE_CHECKING:
    from madpo.envs.dexhands import DexHandsVecEnv
    from madpo.envs.vec_env import MaMuJoCoVecEnv, VecStep

__all__ = ["DexHandsVecEnv", "MaMuJoCoVecEnv", "ScenarioError", "VecStep", "check_scenario", "make_vec_env"]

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
) -> MaMuJoCoVecEnv | DexHandsVecEnv:
    """`n_envs` copies of scenario `name` (e.g. "HalfCheetah-6x1") stepped together in this process.

    obs_mode "global": every agent sees the full state plus a one-hot agent id (the HARL/MADPO setting);
    "local": MaMuJoCo's per-agent observation of joints within `agent_obsk` hops. The same seed gives the
    same trajectories bit for bit. `action_map` (MaMuJoCo; see MaMuJoCoVecEnv._controls): "clip" or
    "affine"; the Bi-DexHands ports clip to [-1, 1] as the originals do, which both names mean there.
    Raises ScenarioError (unknown or Isaac Gym scenario, checked first) or
    ValueError (bad argument), each with a one-line message.
    """
    check_scenario(name)
    from madpo.envs.dexhands import DexHandsVecEnv
    from madpo.envs.vec_env import MaMuJoCoVecEnv

    if name.startswith("MuJoCo-ShadowHand"):  # the Bi-DexHands ports (madpo/envs/dexhands)
        if action_map not in ACTION_MAPS:
            raise ValueError(f"action_map must be one of {', '.join(ACTION_MAPS)}, got {action_map!r}")
        return DexHandsVecEnv(name, n_envs, obs_mode, agent_obsk, seed, max_episode_steps)
    return MaMuJoCoVecEnv(name, n_envs, obs_mode, agent_obsk, seed, max_episode_steps, action_map)
