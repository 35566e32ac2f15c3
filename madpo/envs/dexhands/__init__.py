"""Bi-DexHands tasks (PKU-MARL/DexterousHands) ported to MuJoCo, without Isaac Gym.

Two Shadow Hands (gymnasium-robotics' installed model, assembled with mujoco.MjSpec), two agents, one per
hand, and the task's objects: the egg (`MuJoCo-ShadowHandOver`, `-CatchUnderarm`, `-CatchAbreast`,
`-CatchOver2Underarm`), a double door built from primitives (`-DoorOpenInward`, `-DoorOpenOutward`,
`-DoorCloseInward`, `-DoorCloseOutward`), two blocks on a table (`-BlockStack`), or a pen and its cap
(`-Pen`). Every deliberate difference from the original is listed in DIFFERENCES.md beside this file.
"""

from __future__ import annotations

# Each task kind's module registers its vector env with DexHandsVecEnv on import.
from madpo.envs.dexhands import blocks, doors, pen  # noqa: F401
from madpo.envs.dexhands.scene import TASKS
from madpo.envs.dexhands.vec_env import DexHandsVecEnv

SCENARIOS: tuple[str, ...] = tuple(TASKS)

__all__ = ["SCENARIOS", "TASKS", "DexHandsVecEnv"]
