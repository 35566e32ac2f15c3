"""The four door tasks (DoorOpenInward, DoorOpenOutward, DoorCloseInward, DoorCloseOutward): both hands
work the double door, each its own leaf's handle. Scene: scene._add_door; reward: formulas.door_reward."""

from __future__ import annotations

import numpy as np

from madpo.envs.dexhands import formulas
from madpo.envs.dexhands.scene import DOOR_HANDLE_STANDOFF, DOOR_LEAVES, DOOR_PREFIX, DoorTaskSpec
from madpo.envs.dexhands.vec_env import DexHandsVecEnv


class DoorVecEnv(DexHandsVecEnv, spec_type=DoorTaskSpec):
    """The door tasks. Hand 0 (right) works the leaf at +y, hand 1 (left) the one at -y."""

    task: DoorTaskSpec
    tail_dim = 19  # door pose 7, linear velocity 3, angular velocity 3, left handle 3, right handle 3
    base_at_palm_centre = True

    def _index_task(self) -> None:
        m = self.model
        self._door_root = m.body(f"{DOOR_PREFIX}root").id
        self._leaf_bodies = np.array([m.body(f"{DOOR_PREFIX}{leaf.name}").id for leaf in DOOR_LEAVES])
        hinges = [m.joint(f"{DOOR_PREFIX}{leaf.name}_hinge") for leaf in DOOR_LEAVES]
        self._hinge_qpos = np.array([int(j.qposadr[0]) for j in hinges])
        self._hinge_dof = np.array([int(j.dofadr[0]) for j in hinges])
        # Where the original reads each handle, in its leaf's frame: on the face towards the hands.
        self._handle_offsets = np.array(
            [(*leaf.handle_point, self.task.handle_face * DOOR_HANDLE_STANDOFF) for leaf in DOOR_LEAVES]
        )

    def _reset_task(self, i: int, goal_rand: np.ndarray, rand: np.ndarray) -> None:
        d = self.datas[i]
        d.qpos[self._hinge_qpos] = self.task.start_angle
        # The original writes the same two numbers into the hinges' velocities (1.57 rad/s for the closing
        # tasks, which start against the open limit, so the limit takes it at once).
        d.qvel[self._hinge_dof] = self.task.start_angle

    def handles(self) -> tuple[np.ndarray, np.ndarray]:
        """The (right, left) handle points [n_envs, 3] the original rewards and observes."""
        pos = self._batch["xpos"][:, self._leaf_bodies]
        rot = formulas.wxyz_to_xyzw(self._batch["xquat"][:, self._leaf_bodies])
        points = formulas.offset_point(pos, rot, self._handle_offsets)
        return points[:, 0], points[:, 1]

    def hinge_angles(self) -> np.ndarray:
        """Both hinges' angles [n_envs, 2] (right, left leaf): 0 closed, pi/2 open."""
        return self._batch["qpos"][:, self._hinge_qpos]

    def _tail(self) -> np.ndarray:
        right, left = self.handles()
        return np.concatenate([self._object_state(self._door_root), left, right], axis=-1)

    def _evaluate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        right, left = self.handles()
        reward, succeeded, right_dist, left_dist = formulas.door_reward(
            right,
            left,
            self._hand_points(0)[1],
            self._hand_points(1)[1],
            self.task.opens,
            self.task.reward_offset,
        )
        limit = self.task.finger_reset_distance
        return reward, succeeded, (right_dist >= limit) | (left_dist >= limit)
