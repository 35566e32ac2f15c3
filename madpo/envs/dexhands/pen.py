"""Pen: one hand pulls the cap off the pen that the other holds, the pen lying on a table.
Scene: scene._add_pen; reward: formulas.pen_reward."""

from __future__ import annotations

import numpy as np

from madpo.envs.dexhands import formulas
from madpo.envs.dexhands.scene import PEN_PREFIX, PenTaskSpec, quat_from_euler_zyx
from madpo.envs.dexhands.vec_env import DexHandsVecEnv

# Where the original reads its two handles: the cap's frame + (0, -0.1, 0), the middle of the cap, and the
# body's frame + (0, 0.07, 0), the middle of the barrel the cap leaves free.
CAP_POINT = np.array([0.0, -0.1, 0.0])
BODY_POINT = np.array([0.0, 0.07, 0.0])


class PenVecEnv(DexHandsVecEnv, spec_type=PenTaskSpec):
    """Pen. Hand 0 (right, at +y) works the cap, hand 1 the pen's body."""

    task: PenTaskSpec
    tail_dim = 19  # pen pose 7, linear velocity 3, angular velocity 3, cap point 3, body point 3
    base_at_palm_centre = True

    def _index_task(self) -> None:
        m = self.model
        self._pen_base = m.body(f"{PEN_PREFIX}base").id
        self._pen_body = m.body(f"{PEN_PREFIX}body").id
        self._pen_cap = m.body(f"{PEN_PREFIX}cap").id
        free = m.joint(f"{PEN_PREFIX}free")
        self._pen_qpos, self._pen_dof = int(free.qposadr[0]), int(free.dofadr[0])
        slide = m.joint(f"{PEN_PREFIX}cap_slide")
        self._cap_qpos, self._cap_dof = int(slide.qposadr[0]), int(slide.dofadr[0])
        self._pen_quat = quat_from_euler_zyx(*self.task.pen_euler_zyx)

    def _reset_task(self, i: int, goal_rand: np.ndarray, rand: np.ndarray) -> None:
        # The pen back at its start, at rest, capped (the original's reset noise is 0, its rotation unused).
        d = self.datas[i]
        d.qpos[self._pen_qpos : self._pen_qpos + 3] = self.task.pen_pos
        d.qpos[self._pen_qpos + 3 : self._pen_qpos + 7] = self._pen_quat
        d.qvel[self._pen_dof : self._pen_dof + 6] = 0.0
        d.qpos[self._cap_qpos] = 0.0
        d.qvel[self._cap_dof] = 0.0

    def handles(self) -> tuple[np.ndarray, np.ndarray]:
        """The (cap, body) points [n_envs, 3] the original rewards and observes."""
        cap = formulas.offset_point(*self._body_pose(self._pen_cap), CAP_POINT)
        body = formulas.offset_point(*self._body_pose(self._pen_body), BODY_POINT)
        return cap, body

    def cap_opening(self) -> np.ndarray:
        """How far the cap has slid off [n_envs], metres."""
        return self._batch["qpos"][:, self._cap_qpos]

    def _tail(self) -> np.ndarray:
        cap, body = self.handles()
        return np.concatenate([self._object_state(self._pen_base), cap, body], axis=-1)

    def _evaluate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cap, body = self.handles()
        reward, succeeded, right_dist, left_dist = formulas.pen_reward(
            cap, body, self._hand_points(0)[1], self._hand_points(1)[1]
        )
        # The original also resets when exp(-10 right distance) <= 0, which needs a distance far past 1.5.
        limit = self.task.finger_reset_distance
        return reward, succeeded, (right_dist >= limit) | (left_dist >= limit)
