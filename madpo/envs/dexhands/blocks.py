"""BlockStack: each hand brings its block to the middle of the table, block 2 on top of block 1.
Scene: scene._add_blocks; reward: formulas.block_stack_reward."""

from __future__ import annotations

import numpy as np

from madpo.envs.dexhands import formulas
from madpo.envs.dexhands.scene import BLOCK_PREFIXES, BlockStackTaskSpec, quat_from_euler_zyx
from madpo.envs.dexhands.vec_env import DexHandsVecEnv


class BlockStackVecEnv(DexHandsVecEnv, spec_type=BlockStackTaskSpec):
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
        reward, stack, right_dist, left_dist = formulas.block_stack_reward(
            block1,
            block2,
            self._hand_points(0)[1],
            self._hand_points(1)[1],
            np.asarray(self.task.block_starts[0]),
        )
        limit = self.task.finger_reset_distance
        terminated = (right_dist <= 0.0) | (right_dist >= limit) | (left_dist >= limit)
        return reward, stack > 1.0, terminated
