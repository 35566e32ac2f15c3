"""The four door tasks (DoorOpenInward, DoorOpenOutward, DoorCloseInward, DoorCloseOutward): both hands
work Bi-DexHands' double door, each its own leaf's handle. Spec and task table, the door's geometry and
builder, reward, and the vector env's task part, in that order."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from madpo.envs.dexhands import formulas
from madpo.envs.dexhands.scene import Box, TaskSpec, add_box, quat_from_euler_zyx
from madpo.envs.dexhands.vec_env import DexHandsVecEnv


@dataclass(frozen=True, kw_only=True)
class DoorTaskSpec(TaskSpec):
    """Opening or closing the double door with both hands (DoorOpen/Close Inward/Outward).

    The defaults are what all four share (their cfgs: 250 steps, scales 0.5 / 0.5, no reset noise; the
    door at (0, 0, 0.7)).
    """

    free_base: bool = True
    hand_euler_zyx: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (3.14159, 1.57, 1.57),
        (3.14159, -1.57, 1.57),
    )
    episode_length: int = 250
    reset_dof_pos_noise: float = 0.0
    transition_scale: float = 0.5
    orientation_scale: float = 0.5
    door_pos: tuple[float, float, float] = (0.0, 0.0, 0.7)
    # (0, 3.14159, 0) on the inward tasks: the door turned over, so that its leaves open towards the hands.
    door_euler_zyx: tuple[float, float, float]
    start_angle: float  # both hinges at reset: 0 closed, 1.57 open
    opens: bool  # success when the handles end more (opening) or less (closing) than 0.5 m apart
    handle_face: float  # +1 or -1: the leaves' face whose handles the hands reach (the one facing them)
    reward_offset: float  # the reward's constant term
    finger_reset_distance: float  # reset when a hand's fingertips are this far from its handle, in sum

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        add_door(spec, self)  # below, after the door's geometry


_DOOR_INWARD = (0.0, 3.14159, 0.0)  # the original's from_euler_zyx(0, 3.14159, 0)
_DOOR_OUTWARD = (0.0, 0.0, 0.0)
_DOOR_HANDS_NEAR = ((0.55, 0.2, 0.6), (0.55, -0.2, 0.6))
DOOR_OPEN_ANGLE = 1.57  # the original's closing tasks start both hinges here (not quite the limit pi/2)


TASKS: tuple[DoorTaskSpec, ...] = (
    DoorTaskSpec(
        name="MuJoCo-ShadowHandDoorOpenInward",
        hand_pos=_DOOR_HANDS_NEAR,
        door_euler_zyx=_DOOR_INWARD,
        start_angle=0.0,
        opens=True,
        handle_face=1.0,
        reward_offset=2.0,
        finger_reset_distance=1.5,
    ),
    DoorTaskSpec(
        name="MuJoCo-ShadowHandDoorOpenOutward",
        hand_pos=_DOOR_HANDS_NEAR,
        door_euler_zyx=_DOOR_OUTWARD,
        start_angle=0.0,
        opens=True,
        handle_face=-1.0,
        reward_offset=2.0,
        finger_reset_distance=1.5,
    ),
    DoorTaskSpec(
        name="MuJoCo-ShadowHandDoorCloseInward",
        hand_pos=((0.9, 0.5, 0.6), (0.9, -0.5, 0.6)),
        door_euler_zyx=_DOOR_INWARD,
        start_angle=DOOR_OPEN_ANGLE,
        opens=False,
        handle_face=1.0,
        reward_offset=2.0,
        finger_reset_distance=1.5,
    ),
    DoorTaskSpec(
        name="MuJoCo-ShadowHandDoorCloseOutward",
        hand_pos=_DOOR_HANDS_NEAR,
        door_euler_zyx=_DOOR_OUTWARD,
        start_angle=DOOR_OPEN_ANGLE,
        opens=False,
        handle_face=-1.0,
        reward_offset=6.0,
        finger_reset_distance=3.0,
    ),
)


@dataclass(frozen=True)
class DoorLeaf:
    """One leaf of Bi-DexHands' PartNet door, in the door frame (the URDF's link_0) and metres.

    The boxes are the bounding boxes of the leaf's meshes as the URDF places them (glass, and the two bar
    handles, which it scales by 2); `handle_point` is where the original's reward reads the handle, from
    the hinge in the leaf's frame (its z is +-0.04, the face the hands reach).
    """

    name: str
    hinge: tuple[float, float, float]
    axis: tuple[float, float, float]
    glass: Box
    handle_front: Box  # on the +z face
    handle_back: Box
    handle_point: tuple[float, float]  # (x, y); z = task.handle_face * DOOR_HANDLE_STANDOFF


# Hand 0 ("right") works the leaf of URDF link_1, hand 1 ("left") that of link_2.
DOOR_LEAVES = (
    DoorLeaf(
        name="right_leaf",
        hinge=(-0.4265, 0.4833, 0.0085),
        axis=(0.0, -1.0, 0.0),
        glass=Box((-0.4475, -0.4439, -0.0073), (-0.0070, 0.4811, 0.0103)),
        handle_front=Box((-0.0696, -0.1926, 0.0206), (-0.0344, 0.1068, 0.0912)),
        handle_back=Box((-0.0688, -0.1918, -0.0848), (-0.0336, 0.1074, -0.0142)),
        handle_point=(0.39, -0.5),
    ),
    DoorLeaf(
        name="left_leaf",
        hinge=(0.4204, 0.4833, 0.0056),
        axis=(0.0, 1.0, 0.0),
        glass=Box((0.0031, -0.4439, -0.0073), (0.4436, 0.4811, 0.0103)),
        handle_front=Box((0.0258, -0.1918, 0.0204), (0.0612, 0.1074, 0.0908)),
        handle_back=Box((0.0266, -0.1926, -0.0850), (0.0618, 0.1068, -0.0146)),
        handle_point=(-0.39, -0.5),
    ),
)
# The frame mesh is two rails, at the leaves' ends along the hinge direction.
DOOR_RAILS = (
    Box((-0.8829, -0.4461, -0.0359), (0.8791, -0.4417, 0.0125)),
    Box((-0.8830, 0.4789, -0.0359), (0.8789, 0.4833, 0.0125)),
)
DOOR_HINGE_RANGE = (0.0, math.pi / 2)
DOOR_HANDLE_STANDOFF = 0.04
DOOR_FRAME_RPY = (math.pi / 2, 0.0, -math.pi / 2)  # URDF joint_0: base -> link_0
DOOR_PREFIX = "door/"
# A bar handle's mesh: standoffs at both ends (this fraction of its length each) and the grip bar between
# them, this fraction of its depth thick, on the side away from the glass.
HANDLE_STANDOFF_FRACTION = 0.175
HANDLE_GRIP_FRACTION = 0.45
# Object density (the original's object_asset_options.density) and the shapes' sliding friction. PhysX
# averages two shapes' frictions, MuJoCo takes the larger, or that of the geom of higher priority: the
# door's priority and friction give the original's average for hand (1, from the model) x door (0.1) (see
# DIFFERENCES.md).
DOOR_DENSITY = 500.0
DOOR_FRICTION = (1.0 + 0.1) / 2


def _handle_parts(handle: Box, outward: float) -> list[Box]:
    """A bar handle as three boxes: two standoffs from the glass and the grip bar across their ends."""
    lo, hi = np.asarray(handle.lo), np.asarray(handle.hi)
    end = HANDLE_STANDOFF_FRACTION * (hi[1] - lo[1])
    grip_depth = HANDLE_GRIP_FRACTION * (hi[2] - lo[2])
    grip_lo, grip_hi = lo.copy(), hi.copy()
    grip_lo[1], grip_hi[1] = lo[1] + end, hi[1] - end
    if outward > 0:
        grip_lo[2] = hi[2] - grip_depth
    else:
        grip_hi[2] = lo[2] + grip_depth
    lower_hi, upper_lo = hi.copy(), lo.copy()
    lower_hi[1], upper_lo[1] = lo[1] + end, hi[1] - end
    return [
        Box(tuple(lo), tuple(lower_hi)),
        Box(tuple(grip_lo), tuple(grip_hi)),
        Box(tuple(upper_lo), tuple(hi)),
    ]


def add_door(spec: mujoco.MjSpec, task: DoorTaskSpec) -> None:
    """Bi-DexHands' double door from primitives: a fixed frame of two rails, two glass leaves on vertical
    hinges (0 to pi/2), a bar handle on each face of each leaf. The bodies nest as the URDF's links."""
    shape = dict(density=DOOR_DENSITY, friction=[DOOR_FRICTION, 0.005, 0.0001], priority=1)
    root = spec.worldbody.add_body(
        name=f"{DOOR_PREFIX}root",
        pos=list(task.door_pos),
        quat=quat_from_euler_zyx(*task.door_euler_zyx).tolist(),
    )
    frame = root.add_body(name=f"{DOOR_PREFIX}frame", quat=quat_from_euler_zyx(*DOOR_FRAME_RPY).tolist())
    origin = np.zeros(3)
    for k, rail in enumerate(DOOR_RAILS):
        add_box(frame, rail, origin, f"{DOOR_PREFIX}rail{k}", rgba=[0.45, 0.35, 0.25, 1], **shape)
    rails_y = (DOOR_RAILS[0].hi[1], DOOR_RAILS[1].lo[1])
    for leaf in DOOR_LEAVES:
        hinge = np.asarray(leaf.hinge)
        # The hinge axis, drawn only: the original's frame mesh has no post there.
        frame.add_geom(
            name=f"{DOOR_PREFIX}{leaf.name}_axis",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            fromto=[hinge[0], rails_y[0], hinge[2], hinge[0], rails_y[1], hinge[2]],
            size=[0.006, 0.0, 0.0],
            contype=0,
            conaffinity=0,
            rgba=[0.3, 0.3, 0.3, 1],
        )
        body = frame.add_body(name=f"{DOOR_PREFIX}{leaf.name}", pos=hinge.tolist())
        # The rails overlap the leaves' ends by 2 mm. MuJoCo lets a child touch a parent welded to the world,
        # PhysX never lets an articulation's link touch its parent: exclude the pair, as there.
        spec.add_exclude(bodyname1=frame.name, bodyname2=body.name)
        body.add_joint(
            name=f"{DOOR_PREFIX}{leaf.name}_hinge",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=list(leaf.axis),
            range=np.degrees(DOOR_HINGE_RANGE).tolist(),  # this spec's compiler reads angles in degrees
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
        add_box(
            body, leaf.glass, hinge, f"{DOOR_PREFIX}{leaf.name}_glass", rgba=[0.7, 0.85, 0.95, 0.5], **shape
        )
        for face, handle in ((1.0, leaf.handle_front), (-1.0, leaf.handle_back)):
            for k, part in enumerate(_handle_parts(handle, face)):
                side = "front" if face > 0 else "back"
                add_box(
                    body,
                    part,
                    hinge,
                    f"{DOOR_PREFIX}{leaf.name}_{side}_handle{k}",
                    rgba=[0.8, 0.8, 0.8, 1],
                    **shape,
                )
    # The original's door ignores gravity (disable_gravity); the hinges are vertical, so it only matters
    # for the hinge constraint's load.
    for body in (root, frame, *(spec.body(f"{DOOR_PREFIX}{leaf.name}") for leaf in DOOR_LEAVES)):
        body.gravcomp = 1.0


# Door tasks: both hands' fingertips within this sum of distances of their handles earn the progress term;
# the task is done when the handles are more (opening) or less (closing) than DOOR_SUCCESS_GAP apart in y.
DOOR_NEAR_DISTANCE = 0.5
DOOR_SUCCESS_GAP = 0.5


def door_reward(
    right_handle: np.ndarray,
    left_handle: np.ndarray,
    right_tips: np.ndarray,
    left_tips: np.ndarray,
    opens: bool,
    reward_offset: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The door tasks' reward; returns (reward, succeeded, right finger distance, left finger distance).

    offset - right distance - left distance + progress, where progress (when both hands are near their
    handles) is 2 |gap| opening and 1 - 2 |gap| closing, gap the handles' separation along world y.
    """
    right_dist = formulas.finger_distance(right_handle, right_tips)
    left_dist = formulas.finger_distance(left_handle, left_tips)
    gap = np.abs(right_handle[:, 1] - left_handle[:, 1])
    near = (right_dist < DOOR_NEAR_DISTANCE) & (left_dist < DOOR_NEAR_DISTANCE)
    progress = 2.0 * gap if opens else 1.0 - 2.0 * gap
    reward = reward_offset - right_dist - left_dist + np.where(near, progress, 0.0)
    succeeded = gap > DOOR_SUCCESS_GAP if opens else gap < DOOR_SUCCESS_GAP
    return reward, succeeded, right_dist, left_dist


class DoorVecEnv(DexHandsVecEnv, tasks=TASKS):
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
        reward, succeeded, right_dist, left_dist = door_reward(
            right,
            left,
            self._hand_points(0)[1],
            self._hand_points(1)[1],
            self.task.opens,
            self.task.reward_offset,
        )
        limit = self.task.finger_reset_distance
        return reward, succeeded, (right_dist >= limit) | (left_dist >= limit)
