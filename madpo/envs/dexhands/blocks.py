"""BlockStack: each hand brings its block to the middle of the table, block 2 on top of block 1. Spec and
task, the table and blocks, reward, and the vector env's task part, in that order."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from madpo.envs.dexhands import formulas
from madpo.envs.dexhands.scene import HAND_PREFIXES, TABLE_SIZE, TaskSpec, quat_from_euler_zyx
from madpo.envs.dexhands.vec_env import DexHandsVecEnv


@dataclass(frozen=True, kw_only=True)
class BlockStackTaskSpec(TaskSpec):
    """Stacking two blocks on a table, one per hand (BlockStack)."""

    block_starts: tuple[tuple[float, float, float], tuple[float, float, float]]  # block 1 (right), block 2
    block_euler_zyx: tuple[float, float, float]
    finger_reset_distance: float = 0.75

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        add_blocks(spec, self)


TASKS: tuple[BlockStackTaskSpec, ...] = (
    BlockStackTaskSpec(
        name="MuJoCo-ShadowHandBlockStack",
        free_base=True,
        hand_pos=((0.0, 0.6, 0.7), (0.0, -0.6, 0.7)),
        hand_euler_zyx=((3.14159, 0.0, 3.14), (3.14159, 0.0, 0.0)),
        episode_length=250,
        reset_dof_pos_noise=0.0,
        transition_scale=0.2,
        orientation_scale=0.02,
        block_starts=((0.0, 0.1, 0.625), (0.0, -0.1, 0.625)),
        block_euler_zyx=(1.57, 1.57, 0.0),
    ),
)


BLOCK_PREFIXES = ("block1/", "block2/")
BLOCK_HALF_SIZE = 0.025  # cube_multicolor1.urdf: a 0.05 m box
BLOCK_DENSITY = 100.0  # the original's object_asset_options.density
# PhysX averages two shapes' frictions, MuJoCo takes the larger, or that of the geom of higher priority.
# Priorities and frictions that give the original's averages for the pairs that matter (see DIFFERENCES.md):
# hand (0.5) x block (0.25); block x table (0.2).
BLOCK_HAND_FRICTION = 0.5
BLOCK_FRICTION = (0.5 + 0.25) / 2
TABLE_FRICTION = (0.25 + 0.2) / 2


def add_blocks(spec: mujoco.MjSpec, task: BlockStackTaskSpec) -> None:
    """The table (fixed) and the two free 5 cm blocks resting on it."""
    half = np.asarray(TABLE_SIZE) / 2
    spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[0.0, 0.0, half[2]],
        size=half.tolist(),
        friction=[TABLE_FRICTION, 0.005, 0.0001],
        priority=2,
        rgba=[0.55, 0.5, 0.45, 1],
    )
    for geom in spec.geoms:
        if geom.name.startswith(HAND_PREFIXES) and (geom.contype or geom.conaffinity):
            geom.friction = [BLOCK_HAND_FRICTION, *geom.friction[1:]]
    quat = quat_from_euler_zyx(*task.block_euler_zyx).tolist()
    for prefix, start, rgba in zip(
        BLOCK_PREFIXES, task.block_starts, ([0.9, 0.3, 0.2, 1], [0.2, 0.4, 0.9, 1]), strict=True
    ):
        block = spec.worldbody.add_body(name=f"{prefix}block", pos=list(start), quat=quat)
        block.add_freejoint(name=f"{prefix}free")
        block.add_geom(
            name=f"{prefix}geom",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[BLOCK_HALF_SIZE] * 3,
            density=BLOCK_DENSITY,
            friction=[BLOCK_FRICTION, 0.005, 0.0001],
            priority=1,
            rgba=rgba,
        )


# BlockStack: block 1 belongs at STACK_BASE_OFFSET from its own start, block 2 a block's height above it.
STACK_BASE_OFFSET = np.array([0.0, -0.1, 0.0])
STACK_HEIGHT = 0.05
STACK_NEAR_DISTANCE = 0.5  # both hands' fingertips within this (sum) of their blocks earn the lift term
STACK_REACH = 0.07  # both blocks within this of their stack positions earn the stack term


def block_stack_reward(
    block1: np.ndarray, block2: np.ndarray, right_tips: np.ndarray, left_tips: np.ndarray, target: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """BlockStack's reward; returns (reward, stack term, right finger distance, left finger distance).

    `target` is block 1's start. 1.5 - right distance - left distance + 2 (0.24 - d1 - d2) when both hands
    are near their blocks + 50 (0.05 - |z error of block 2|) when both blocks are within 0.07 of their stack
    positions (d1: block 2 to the top position, d2: block 1 to the base position).
    """
    base = target + STACK_BASE_OFFSET
    top = base + np.array([0.0, 0.0, STACK_HEIGHT])
    top_dist = np.linalg.norm(top - block2, axis=-1)
    base_dist = np.linalg.norm(base - block1, axis=-1)
    right_dist = formulas.finger_distance(block1, right_tips)
    left_dist = formulas.finger_distance(block2, left_tips)
    near = (right_dist < STACK_NEAR_DISTANCE) & (left_dist < STACK_NEAR_DISTANCE)
    lift = np.where(near, (0.24 - top_dist - base_dist) * 2.0, 0.0)
    stacked = (base_dist < STACK_REACH) & (top_dist < STACK_REACH)
    stack = np.where(stacked, (STACK_HEIGHT - np.abs(top[..., 2] - block2[:, 2])) * 50.0, 0.0)
    return 1.5 - right_dist - left_dist + lift + stack, stack, right_dist, left_dist


class BlockStackVecEnv(DexHandsVecEnv, tasks=TASKS):
    """BlockStack. Hand 0 (right) moves block 1 (starting at +y), hand 1 (left) block 2."""

    task: BlockStackTaskSpec
    tail_dim = 26  # per block: pose 7, linear velocity 3, angular velocity 3
    base_at_palm_centre = True

    def _index_task(self) -> None:
        m = self.model
        self._block_bodies = np.array([m.body(f"{p}block").id for p in BLOCK_PREFIXES])
        self._block_qpos = np.array([int(m.joint(f"{p}free").qposadr[0]) for p in BLOCK_PREFIXES])
        self._block_dof = np.array([int(m.joint(f"{p}free").dofadr[0]) for p in BLOCK_PREFIXES])
        self._block_quat = quat_from_euler_zyx(*self.task.block_euler_zyx)

    def _reset_task(self, i: int, goal_rand: np.ndarray, rand: np.ndarray) -> None:
        # Both blocks back at their starts, at rest (the original's reset noise is 0 and its rotation unused).
        d = self.datas[i]
        for qpos, dof, start in zip(self._block_qpos, self._block_dof, self.task.block_starts, strict=True):
            d.qpos[qpos : qpos + 3] = start
            d.qpos[qpos + 3 : qpos + 7] = self._block_quat
            d.qvel[dof : dof + 6] = 0.0

    def blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """Block 1's and block 2's positions [n_envs, 3]."""
        pos = self._batch["xpos"][:, self._block_bodies]
        return pos[:, 0], pos[:, 1]

    def _tail(self) -> np.ndarray:
        return np.concatenate([self._object_state(body) for body in self._block_bodies], axis=-1)

    def _evaluate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        block1, block2 = self.blocks()
        reward, stack, right_dist, left_dist = block_stack_reward(
            block1,
            block2,
            self._hand_points(0)[1],
            self._hand_points(1)[1],
            np.asarray(self.task.block_starts[0]),
        )
        limit = self.task.finger_reset_distance
        terminated = (right_dist <= 0.0) | (right_dist >= limit) | (left_dist >= limit)
        return reward, stack > 1.0, terminated
