"""Pen: one hand pulls the cap off the pen that the other holds, the pen lying on a table. Spec and task,
the pen's geometry and builder, reward, and the vector env's task part, in that order."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from madpo.envs.dexhands import formulas
from madpo.envs.dexhands.scene import TABLE_SIZE, Box, TaskSpec, add_box, quat_from_euler_zyx
from madpo.envs.dexhands.vec_env import DexHandsVecEnv


@dataclass(frozen=True, kw_only=True)
class PenTaskSpec(TaskSpec):
    """Pulling the cap off a pen lying on a table, one hand on the cap, the other on the pen (Pen)."""

    pen_pos: tuple[float, float, float]
    pen_euler_zyx: tuple[float, float, float]
    finger_reset_distance: float = 1.5

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        add_pen(spec, self)


TASKS: tuple[PenTaskSpec, ...] = (
    PenTaskSpec(
        name="MuJoCo-ShadowHandPen",
        free_base=True,
        hand_pos=((0.55, 0.2, 0.8), (0.55, -0.2, 0.8)),
        hand_euler_zyx=((3.14159, 0.0, 1.57), (3.14159, 0.0, 1.57)),
        episode_length=125,
        reset_dof_pos_noise=0.0,
        transition_scale=0.5,
        orientation_scale=0.1,
        pen_pos=(0.0, 0.0, 0.6),
        pen_euler_zyx=(1.57, 1.57, 0.0),
    ),
)


@dataclass(frozen=True)
class Cylinder:
    """A cylinder along the pen's axis (y of its frame), from y0 to y1, of radius r."""

    y0: float
    y1: float
    radius: float


# Bi-DexHands' PartNet pen as its URDF scales it (0.2), in the frame of its body link (link_1), metres: the
# bounding boxes of its meshes, the round ones as cylinders about the pen's axis at PEN_AXIS_XZ.
PEN_AXIS_XZ = (-0.00025, -0.00125)
PEN_BODY = (
    Cylinder(-0.1589, -0.1505, 0.0015),  # the writing tip, inside the cap
    Cylinder(-0.1505, -0.0484, 0.0099),
    Cylinder(-0.0484, 0.1773, 0.0105),
    Cylinder(0.1773, 0.2000, 0.0093),  # the end
)
PEN_CAP = Cylinder(-0.1718, -0.0405, 0.01145)
PEN_CLIP = Box((-0.0068, -0.1487, 0.0080), (0.0063, -0.0496, 0.0232))
PEN_CAP_AXIS = (0.0, -1.0, 0.0)  # the URDF's prismatic joint: the cap slides off along -y
PEN_CAP_RANGE = (0.0, 0.492)
PEN_BODY_RPY = (math.pi / 2, 0.0, -math.pi / 2)  # URDF joint_1: base -> link_1 (fixed)
PEN_PREFIX = "pen/"
PEN_DENSITY = 500.0


def add_pen(spec: mujoco.MjSpec, task: PenTaskSpec) -> None:
    """The fixed table and the free pen on it: its body (link_1), the cap (link_0) sliding along its axis."""
    half = np.asarray(TABLE_SIZE) / 2
    spec.worldbody.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0.0, 0.0, half[2]], size=half.tolist()
    )
    base = spec.worldbody.add_body(
        name=f"{PEN_PREFIX}base",
        pos=list(task.pen_pos),
        quat=quat_from_euler_zyx(*task.pen_euler_zyx).tolist(),
    )
    base.add_freejoint(name=f"{PEN_PREFIX}free")
    body = base.add_body(name=f"{PEN_PREFIX}body", quat=quat_from_euler_zyx(*PEN_BODY_RPY).tolist())
    cap = body.add_body(name=f"{PEN_PREFIX}cap")
    cap.add_joint(
        name=f"{PEN_PREFIX}cap_slide",
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=list(PEN_CAP_AXIS),
        range=list(PEN_CAP_RANGE),
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
    )
    x, z = PEN_AXIS_XZ
    parts = [(body, f"body{k}", part, [0.2, 0.2, 0.25, 1]) for k, part in enumerate(PEN_BODY)]
    for owner, name, part, rgba in [*parts, (cap, "cap", PEN_CAP, [0.2, 0.35, 0.8, 1])]:
        owner.add_geom(
            name=f"{PEN_PREFIX}{name}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            fromto=[x, part.y0, z, x, part.y1, z],
            size=[part.radius, 0.0, 0.0],
            density=PEN_DENSITY,
            rgba=rgba,
        )
    add_box(cap, PEN_CLIP, np.zeros(3), f"{PEN_PREFIX}clip", density=PEN_DENSITY, rgba=[0.7, 0.7, 0.75, 1])


# Pen: both hands' fingertips within this sum of distances of their handle points earn the pull term; the
# cap is off when the two points are more than PEN_OPEN_DISTANCE apart.
PEN_NEAR_DISTANCE = 0.75
PEN_OPEN_DISTANCE = 0.3


def pen_reward(
    cap_point: np.ndarray, body_point: np.ndarray, right_tips: np.ndarray, left_tips: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pen's reward; returns (reward, succeeded, right finger distance, left finger distance).

    exp(-10 right distance) + exp(-10 left distance) + pull, where pull (when both distances are < 0.75)
    is 5 |cap point - body point| - 0.8; hand 0 (right) holds the cap, hand 1 the pen's body.
    """
    right_dist = formulas.finger_distance(cap_point, right_tips)
    left_dist = formulas.finger_distance(body_point, left_tips)
    apart = np.linalg.norm(cap_point - body_point, axis=-1)
    near = (right_dist < PEN_NEAR_DISTANCE) & (left_dist < PEN_NEAR_DISTANCE)
    reward = np.exp(-10.0 * right_dist) + np.exp(-10.0 * left_dist) + np.where(near, 5.0 * apart - 0.8, 0.0)
    return reward, apart > PEN_OPEN_DISTANCE, right_dist, left_dist


# Where the original reads its two handles: the cap's frame + (0, -0.1, 0), the middle of the cap, and the
# body's frame + (0, 0.07, 0), the middle of the barrel the cap leaves free.
CAP_POINT = np.array([0.0, -0.1, 0.0])
BODY_POINT = np.array([0.0, 0.07, 0.0])


class PenVecEnv(DexHandsVecEnv, tasks=TASKS):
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
        reward, succeeded, right_dist, left_dist = pen_reward(
            cap, body, self._hand_points(0)[1], self._hand_points(1)[1]
        )
        # The original also resets when exp(-10 right distance) <= 0, which needs a distance far past 1.5.
        limit = self.task.finger_reset_distance
        return reward, succeeded, (right_dist >= limit) | (left_dist >= limit)
