"""The egg tasks (Over, CatchUnderarm, CatchAbreast, CatchOver2Underarm): one hand throws or hands over the
egg, the other brings it to a goal pose. Spec and task table, scene (the egg and its goal marker), reward,
and the vector env's task part, in that order."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from madpo.envs.dexhands import formulas
from madpo.envs.dexhands.scene import TaskSpec, source_spec
from madpo.envs.dexhands.vec_env import DexHandsVecEnv

EGG_PREFIX = "egg/"
OBJECT_DENSITY = 500.0  # the original loads the egg with density 500


@dataclass(frozen=True, kw_only=True)
class EggTaskSpec(TaskSpec):
    """A task of passing the egg to a goal pose (Over, CatchUnderarm, CatchAbreast, CatchOver2Underarm)."""

    object_start: tuple[float, float, float]
    goal_offset: tuple[float, float, float]  # goal position = object start + offset
    fall_height: float  # reset (terminate) when the egg's z <= this
    reset_position_noise: float
    # CatchAbreast also resets when a palm drifts `anchor_drift` from its anchor point, CatchOver2Underarm
    # when a hand's base (its root, the mount) does.
    palm_anchors: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    base_anchors: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    anchor_drift: float = 0.1
    dist_reward_scale: float = 50.0
    success_distance: float = 0.03

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        add_egg(spec, self)


def add_egg(spec: mujoco.MjSpec, task: EggTaskSpec) -> None:
    """The model's egg at the object start and a collision-free goal marker (mocap)."""
    source = source_spec()
    holder = spec.worldbody.add_frame(pos=list(task.object_start))
    egg = holder.attach_body(source.body("object"), EGG_PREFIX, "")
    egg.pos = [0.0, 0.0, 0.0]
    for geom in egg.geoms:
        if geom.name == f"{EGG_PREFIX}object":
            geom.density = OBJECT_DENSITY
    goal = spec.worldbody.add_body(
        name="goal", mocap=True, pos=list(np.add(task.object_start, task.goal_offset))
    )
    goal.add_geom(
        type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
        size=[0.03, 0.03, 0.04],
        contype=0,
        conaffinity=0,
        rgba=[0.6, 0.72, 0.98, 0.4],
    )


TASKS: tuple[EggTaskSpec, ...] = (
    EggTaskSpec(
        name="MuJoCo-ShadowHandOver",
        free_base=False,
        hand_pos=((0.0, 0.0, 0.5), (0.0, -1.0, 0.5)),
        hand_euler_zyx=((0.0, 0.0, 0.0), (0.0, 0.0, 3.1415)),
        object_start=(0.0, -0.39, 0.54),
        goal_offset=(0.0, -0.25, 0.0),
        episode_length=75,
        fall_height=0.2,
        reset_position_noise=0.01,
        reset_dof_pos_noise=0.2,
    ),
    EggTaskSpec(
        name="MuJoCo-ShadowHandCatchUnderarm",
        free_base=True,
        hand_pos=((0.0, 0.0, 0.5), (0.0, -1.15, 0.5)),
        hand_euler_zyx=((0.0, 0.0, 0.0), (0.0, 0.0, 3.1415)),
        object_start=(0.0, -0.39, 0.54),
        goal_offset=(0.0, -0.4, 0.0),
        episode_length=75,
        fall_height=0.1,
        reset_position_noise=0.01,
        reset_dof_pos_noise=0.2,
        transition_scale=0.05,
        orientation_scale=0.5,
    ),
    EggTaskSpec(
        name="MuJoCo-ShadowHandCatchAbreast",
        free_base=True,
        hand_pos=((0.0, -0.55, 0.5), (0.0, -1.15, 0.5)),
        hand_euler_zyx=((0.0, 0.3925, -1.57), (0.0, -0.3925, -1.57)),
        object_start=(-0.39, -0.55, 0.54),
        goal_offset=(0.0, -0.6, 0.0),
        episode_length=150,
        fall_height=0.2,
        reset_position_noise=0.0,
        reset_dof_pos_noise=0.0,
        transition_scale=0.5,
        orientation_scale=1.0,
        palm_anchors=((-0.3, -0.55, 0.5), (-0.3, -1.15, 0.5)),
    ),
    EggTaskSpec(
        name="MuJoCo-ShadowHandCatchOver2Underarm",
        free_base=True,
        hand_pos=((0.0, 0.0, 0.5), (0.0, -0.8, 0.5)),
        hand_euler_zyx=((1.57 + 0.1, 3.14, 0.0), (0.0, 0.0, 3.1415)),
        object_start=(0.0, 0.05, 1.0),
        goal_offset=(0.0, -0.45, -0.45),
        episode_length=75,
        fall_height=0.3,
        reset_position_noise=0.0,
        reset_dof_pos_noise=0.0,
        transition_scale=0.1,
        orientation_scale=2.0,
        base_anchors=((0.0, 0.0, 0.5), (0.0, -0.8, 0.5)),
        dist_reward_scale=20.0,
    ),
)


def hand_reward(
    object_pos: np.ndarray,
    object_rot: np.ndarray,
    goal_pos: np.ndarray,
    goal_rot: np.ndarray,
    dist_reward_scale: float,
) -> tuple[np.ndarray, np.ndarray]:
    """exp(-0.2 (dist_reward_scale * |goal - object| + rotation distance)); returns (reward, distance).

    The original's success bonus and fall penalty are zero for these tasks (the bonus needs a goal
    distance <= 0, the penalty is 0.0 in the cfg), so this is the whole reward.
    """
    goal_dist = np.linalg.norm(goal_pos - object_pos, axis=-1)
    rot_dist = formulas.rotation_distance(object_rot, goal_rot)
    return np.exp(-0.2 * (goal_dist * dist_reward_scale + rot_dist)), goal_dist


class EggVecEnv(DexHandsVecEnv, tasks=TASKS):
    """The egg tasks: bring the egg to a goal pose (Over, CatchUnderarm, CatchAbreast, CatchOver2Underarm)."""

    task: EggTaskSpec
    tail_dim = 24  # object pose 7, linear velocity 3, angular velocity 3, goal pose 7, rotation difference 4

    def _init_task_state(self) -> None:
        self._goal_pos = np.zeros((self.n_envs, 3))
        self._goal_rot = np.zeros((self.n_envs, 4))  # xyzw

    def _task_state(self) -> dict[str, np.ndarray]:
        return {"goal_pos": self._goal_pos, "goal_rot": self._goal_rot}

    def _index_task(self) -> None:
        m = self.model
        self._egg_body = m.body(f"{EGG_PREFIX}object").id
        egg_joint = m.body_jntadr[self._egg_body]
        self._egg_qpos = int(m.jnt_qposadr[egg_joint])
        self._goal_mocap = int(m.body_mocapid[m.body("goal").id])

    def _reset_task(self, i: int, goal_rand: np.ndarray, rand: np.ndarray) -> None:
        task, d = self.task, self.datas[i]
        self._goal_pos[i] = np.add(task.object_start, task.goal_offset)
        self._goal_rot[i] = formulas.randomize_rotation(goal_rand[:1], goal_rand[1:2])[0]
        d.mocap_pos[self._goal_mocap] = self._goal_pos[i]
        d.mocap_quat[self._goal_mocap] = formulas.xyzw_to_wxyz(self._goal_rot[i])
        # The egg's body frame sits at the object start (qpos holds the free joint's offset from it).
        start = np.asarray(task.object_start)
        d.qpos[self._egg_qpos : self._egg_qpos + 3] = start + task.reset_position_noise * rand[0:3]
        object_rot = formulas.randomize_rotation(rand[3:4], rand[4:5])[0]
        d.qpos[self._egg_qpos + 3 : self._egg_qpos + 7] = formulas.xyzw_to_wxyz(object_rot)

    def _object_pos(self) -> np.ndarray:
        return self._batch["xpos"][:, self._egg_body]

    def _object_rot(self) -> np.ndarray:
        return formulas.wxyz_to_xyzw(self._batch["xquat"][:, self._egg_body])

    def _tail(self) -> np.ndarray:
        rot_diff = formulas.quat_mul(self._object_rot(), formulas.quat_conjugate(self._goal_rot))
        return np.concatenate(
            [self._object_state(self._egg_body), self._goal_pos, self._goal_rot, rot_diff], axis=-1
        )

    def _evaluate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        task = self.task
        reward, goal_dist = hand_reward(
            self._object_pos(), self._object_rot(), self._goal_pos, self._goal_rot, task.dist_reward_scale
        )
        terminated = self._object_pos()[:, 2] <= task.fall_height
        # CatchAbreast ends when a palm leaves its anchor, CatchOver2Underarm when a hand's base does.
        for bodies, anchors in (
            (self._palm_bodies, task.palm_anchors),
            (self._mount_bodies, task.base_anchors),
        ):
            if anchors is not None:
                drift = np.linalg.norm(self._batch["xpos"][:, bodies] - np.asarray(anchors), axis=-1)
                terminated |= (drift >= task.anchor_drift).any(axis=1)
        return reward, goal_dist < task.success_distance, terminated
