"""Bi-DexHands tasks (PKU-MARL/DexterousHands) ported to MuJoCo, without Isaac Gym.

Two Shadow Hands (gymnasium-robotics' installed model, assembled with mujoco.MjSpec), two agents, one per
hand, and the task's objects: the egg (`MuJoCo-ShadowHandOver`, `-CatchUnderarm`, `-CatchAbreast`,
`-CatchOver2Underarm`), a double door built from primitives (`-DoorOpenInward`, `-DoorOpenOutward`,
`-DoorCloseInward`, `-DoorCloseOutward`), two blocks on a table (`-BlockStack`), or a pen and its cap
(`-Pen`). Every deliberate difference from the original is listed in DIFFERENCES.md beside this file.

One module per kind of task holds all of that kind: its TaskSpec and task table, its objects' geometry and
builder, its reward, and its vector env (eggs.py, doors.py, blocks.py, pen.py). What they share: scene.py
(the hands, the scene builder), vec_env.py (hands, actions, stepping, observation layout, checkpoints) and
formulas.py (quaternion and point math).
"""

from __future__ import annotations

from madpo.envs.catalog import MUJOCO_DEXHANDS_SCENARIOS

# Each kind's module registers its tasks and vector env with DexHandsVecEnv on import.
from madpo.envs.dexhands import blocks, doors, eggs, pen  # noqa: F401
from madpo.envs.dexhands.scene import TaskSpec
from madpo.envs.dexhands.vec_env import DexHandsVecEnv

if set(DexHandsVecEnv.registered) != set(MUJOCO_DEXHANDS_SCENARIOS):
    raise RuntimeError("the Shadow Hand tasks defined here and the scenario catalog's list differ")
# Every task by name, in the catalog's order.
TASKS: dict[str, TaskSpec] = {name: DexHandsVecEnv.registered[name] for name in MUJOCO_DEXHANDS_SCENARIOS}
SCENARIOS: tuple[str, ...] = tuple(TASKS)

__all__ = ["SCENARIOS", "TASKS", "DexHandsVecEnv"]
