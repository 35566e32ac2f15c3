"""The three Bi-DexHands scenes, built with mujoco.MjSpec from gymnasium-robotics' Shadow Hand model.

Nothing here is XML: the hand (`robot0:hand mount` subtree with its actuators, contact pairs and the four
coupling tendons) and the egg (`object` body) are read from the package's own `manipulate_egg.xml` and
attached twice/once at the poses of the original Isaac Gym tasks (PKU-MARL/DexterousHands). See
DIFFERENCES.md for what differs from the original and why.
"""

from __future__ import annotations

import functools
import importlib.util
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

# Control at 60 Hz with 2 physics substeps, as the original's sim config (dt 1/60, substeps 2).
CONTROL_DT = 1.0 / 60.0
SUBSTEPS = 2

HAND_PREFIXES = ("rh/", "lh/")  # hand 0 (DexterousHands "robot0", right) and hand 1 ("robot1", left)
EGG_PREFIX = "egg/"
FINGERTIPS = ("ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal")
# The four tendons DexterousHands keeps (it tunes them: limit stiffness 30, damping 0.1); the other
# 40 fixed tendons of the OpenAI model only duplicate joint limits and are dropped, as there.
COUPLING_TENDONS = ("T_FFJ1c", "T_MFJ1c", "T_RFJ1c", "T_LFJ1c")
OBJECT_DENSITY = 500.0  # the original loads the egg with density 500
# PhysX linear/angular damping of the free-floating hands (asset options linear/angular_damping = 100).
FREE_BASE_DAMPING = 100.0


def quat_from_euler_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Isaac Gym's Quat.from_euler_zyx(roll, pitch, yaw) as a MuJoCo (w, x, y, z) quaternion."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            sy * cp * sr + cy * sp * cr,
            sy * cp * cr - cy * sp * sr,
        ]
    )


@dataclass(frozen=True, kw_only=True)
class TaskSpec:
    """What every task has: the two hands, their control, the episode length (original task file and cfg)."""

    name: str
    free_base: bool  # hands driven by forearm forces/torques (26 actions) instead of fixed (20 actions)
    hand_pos: tuple[tuple[float, float, float], tuple[float, float, float]]
    hand_euler_zyx: tuple[tuple[float, float, float], tuple[float, float, float]]  # (roll, pitch, yaw)
    episode_length: int
    reset_dof_pos_noise: float
    transition_scale: float = 0.0
    orientation_scale: float = 0.0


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


@dataclass(frozen=True, kw_only=True)
class BlockStackTaskSpec(TaskSpec):
    """Stacking two blocks on a table, one per hand (BlockStack)."""

    block_starts: tuple[tuple[float, float, float], tuple[float, float, float]]  # block 1 (right), block 2
    block_euler_zyx: tuple[float, float, float]
    finger_reset_distance: float = 0.75


@dataclass(frozen=True, kw_only=True)
class PenTaskSpec(TaskSpec):
    """Pulling the cap off a pen lying on a table, one hand on the cap, the other on the pen (Pen)."""

    pen_pos: tuple[float, float, float]
    pen_euler_zyx: tuple[float, float, float]
    finger_reset_distance: float = 1.5


_DOOR_INWARD = (0.0, 3.14159, 0.0)  # the original's from_euler_zyx(0, 3.14159, 0)
_DOOR_OUTWARD = (0.0, 0.0, 0.0)
_DOOR_HANDS_NEAR = ((0.55, 0.2, 0.6), (0.55, -0.2, 0.6))
DOOR_OPEN_ANGLE = 1.57  # the original's closing tasks start both hinges here (not quite the limit pi/2)


TASKS: dict[str, TaskSpec] = {
    "MuJoCo-ShadowHandOver": EggTaskSpec(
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
    "MuJoCo-ShadowHandCatchUnderarm": EggTaskSpec(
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
    "MuJoCo-ShadowHandCatchAbreast": EggTaskSpec(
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
    "MuJoCo-ShadowHandDoorOpenInward": DoorTaskSpec(
        name="MuJoCo-ShadowHandDoorOpenInward",
        hand_pos=_DOOR_HANDS_NEAR,
        door_euler_zyx=_DOOR_INWARD,
        start_angle=0.0,
        opens=True,
        handle_face=1.0,
        reward_offset=2.0,
        finger_reset_distance=1.5,
    ),
    "MuJoCo-ShadowHandDoorOpenOutward": DoorTaskSpec(
        name="MuJoCo-ShadowHandDoorOpenOutward",
        hand_pos=_DOOR_HANDS_NEAR,
        door_euler_zyx=_DOOR_OUTWARD,
        start_angle=0.0,
        opens=True,
        handle_face=-1.0,
        reward_offset=2.0,
        finger_reset_distance=1.5,
    ),
    "MuJoCo-ShadowHandDoorCloseInward": DoorTaskSpec(
        name="MuJoCo-ShadowHandDoorCloseInward",
        hand_pos=((0.9, 0.5, 0.6), (0.9, -0.5, 0.6)),
        door_euler_zyx=_DOOR_INWARD,
        start_angle=DOOR_OPEN_ANGLE,
        opens=False,
        handle_face=1.0,
        reward_offset=2.0,
        finger_reset_distance=1.5,
    ),
    "MuJoCo-ShadowHandDoorCloseOutward": DoorTaskSpec(
        name="MuJoCo-ShadowHandDoorCloseOutward",
        hand_pos=_DOOR_HANDS_NEAR,
        door_euler_zyx=_DOOR_OUTWARD,
        start_angle=DOOR_OPEN_ANGLE,
        opens=False,
        handle_face=-1.0,
        reward_offset=6.0,
        finger_reset_distance=3.0,
    ),
    "MuJoCo-ShadowHandBlockStack": BlockStackTaskSpec(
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
    "MuJoCo-ShadowHandPen": PenTaskSpec(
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
    "MuJoCo-ShadowHandCatchOver2Underarm": EggTaskSpec(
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
}


def hand_asset_dir() -> Path:
    """gymnasium-robotics' Shadow Hand assets, found without importing the package (its import prints)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError(
            "gymnasium-robotics is not installed; the MuJoCo Shadow Hand tasks need its hand model"
        )
    return Path(spec.submodule_search_locations[0]) / "envs" / "assets" / "hand"


def _source_spec() -> mujoco.MjSpec:
    # A fresh copy each time: attaching moves the subtree out of its source spec.
    return mujoco.MjSpec.from_file(str(hand_asset_dir() / "manipulate_egg.xml"))


def _body_quat(spec: mujoco.MjSpec, body: mujoco.MjsBody) -> np.ndarray:
    """A body's orientation relative to its parent, also when the file gives it as euler angles."""
    if body.alt.type == mujoco.mjtOrientation.mjORIENTATION_QUAT:
        return np.array(body.quat, dtype=float)
    quat = mujoco.MjSpec.resolve_orientation(spec.compiler.degree, spec.compiler.eulerseq, body.alt)
    return np.array(quat, dtype=float)


def _add_free_base(mount: mujoco.MjsBody, world_from_mount: np.ndarray, prefix: str) -> None:
    """World-aligned x/y/z slides then a ball joint at the mount: the free root of the original's hand."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, world_from_mount)
    rot = rot.reshape(3, 3)
    for axis_index, axis_name in enumerate("xyz"):
        # Joint axes are in the mount's frame; these are the world axes expressed there.
        mount.add_joint(
            name=f"{prefix}base_slide_{axis_name}",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=rot[axis_index, :].copy(),
            limited=mujoco.mjtLimited.mjLIMITED_FALSE,
            armature=0.0,
            frictionloss=0.0,
        )
    mount.add_joint(
        name=f"{prefix}base_ball",
        type=mujoco.mjtJoint.mjJNT_BALL,
        limited=mujoco.mjtLimited.mjLIMITED_FALSE,
        armature=0.0,
        frictionloss=0.0,
    )


def _let_hands_touch(spec: mujoco.MjSpec) -> None:
    """Make the two hands collide with each other, as in the original, where both share a collision group.

    The model's hand geoms are contype 1 / conaffinity 0 (no hand-hand contacts). A second bit does it: hand 0
    geoms get contype 1|2, hand 1 geoms conaffinity 2, so only hand 0 x hand 1 pairs are added, and contacts
    with the egg and the floor (contype = conaffinity = 1) stay as they were.
    """
    for geom in spec.geoms:
        if geom.contype == 0 and geom.conaffinity == 0:
            continue  # visual meshes
        if geom.name.startswith(HAND_PREFIXES[0]):
            geom.contype |= 2
        elif geom.name.startswith(HAND_PREFIXES[1]):
            geom.conaffinity |= 2


def _add_egg(spec: mujoco.MjSpec, task: EggTaskSpec) -> None:
    """The model's egg at the object start and a collision-free goal marker (mocap)."""
    source = _source_spec()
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


@dataclass(frozen=True)
class Box:
    """An axis-aligned box by its corners, in the coordinates of the frame it is given in."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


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
# Object density (the original's object_asset_options.density) and the shapes' sliding friction.
DOOR_DENSITY = 500.0
BLOCK_DENSITY = 100.0
BLOCK_HALF_SIZE = 0.025  # cube_multicolor1.urdf: a 0.05 m box
TABLE_SIZE = (0.5, 1.0, 0.6)  # the original's table box, centred below its top at z 0.6
BLOCK_PREFIXES = ("block1/", "block2/")
# PhysX averages two shapes' frictions, MuJoCo takes the larger, or that of the geom of higher priority.
# Priorities and frictions that give the original's averages for the pairs that matter (see DIFFERENCES.md):
# hand (1, from the model) x door (0.1); hand (0.5) x block (0.25); block x table (0.2).
DOOR_FRICTION = (1.0 + 0.1) / 2
BLOCK_HAND_FRICTION = 0.5
BLOCK_FRICTION = (0.5 + 0.25) / 2
TABLE_FRICTION = (0.25 + 0.2) / 2


def _add_box(body: mujoco.MjsBody, box: Box, origin: np.ndarray, name: str, **attributes: object) -> None:
    """A box geom with corners `box`, in a body whose frame sits at `origin` of the boxes' frame."""
    lo, hi = np.asarray(box.lo), np.asarray(box.hi)
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=((lo + hi) / 2 - origin).tolist(),
        size=((hi - lo) / 2).tolist(),
        **attributes,
    )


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


def _add_door(spec: mujoco.MjSpec, task: DoorTaskSpec) -> None:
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
        _add_box(frame, rail, origin, f"{DOOR_PREFIX}rail{k}", rgba=[0.45, 0.35, 0.25, 1], **shape)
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
        _add_box(
            body, leaf.glass, hinge, f"{DOOR_PREFIX}{leaf.name}_glass", rgba=[0.7, 0.85, 0.95, 0.5], **shape
        )
        for face, handle in ((1.0, leaf.handle_front), (-1.0, leaf.handle_back)):
            for k, part in enumerate(_handle_parts(handle, face)):
                side = "front" if face > 0 else "back"
                _add_box(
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


def _add_blocks(spec: mujoco.MjSpec, task: BlockStackTaskSpec) -> None:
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


def _add_pen(spec: mujoco.MjSpec, task: PenTaskSpec) -> None:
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
    _add_box(cap, PEN_CLIP, np.zeros(3), f"{PEN_PREFIX}clip", density=PEN_DENSITY, rgba=[0.7, 0.7, 0.75, 1])


ADD_OBJECTS = {
    EggTaskSpec: _add_egg,
    DoorTaskSpec: _add_door,
    BlockStackTaskSpec: _add_blocks,
    PenTaskSpec: _add_pen,
}


def build_spec(task: TaskSpec) -> mujoco.MjSpec:
    """The task's scene: floor, two hands, and the task's objects (egg and goal marker, door, or blocks)."""
    spec = mujoco.MjSpec()
    spec.modelname = task.name
    spec.option.timestep = CONTROL_DT / SUBSTEPS
    # Implicit joint damping keeps the light finger links (armature 1e-3, damping 0.1) and the heavily
    # damped free base stable at the original's 120 Hz physics rate.
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1])

    for hand_index, prefix in enumerate(HAND_PREFIXES):
        source = _source_spec()
        world_from_actor = quat_from_euler_zyx(*task.hand_euler_zyx[hand_index])
        frame = source.body("robot0:hand mount")
        mount_quat = _body_quat(source, frame)
        holder = spec.worldbody.add_frame(pos=list(task.hand_pos[hand_index]), quat=world_from_actor.tolist())
        mount = holder.attach_body(frame, prefix, "")
        # The original places the asset's root at the actor pose (its own offset dropped) and keeps the
        # root's orientation, which is what puts the egg start 0.39 m in front of the mount on the palm.
        mount.pos = [0.0, 0.0, 0.0]
        world_from_mount = np.zeros(4)
        mujoco.mju_mulQuat(world_from_mount, world_from_actor, mount_quat)
        if task.free_base:
            _add_free_base(mount, world_from_mount, prefix)
    # Hands ignore gravity in the original (disable_gravity); gravcomp is MuJoCo's equivalent.
    for body in spec.bodies:
        if body.name.startswith(HAND_PREFIXES):
            body.gravcomp = 1.0
    _let_hands_touch(spec)

    ADD_OBJECTS[type(task)](spec, task)

    keep = {f"{p}robot0:{t}" for p in HAND_PREFIXES for t in COUPLING_TENDONS}
    for tendon in list(spec.tendons):
        if tendon.name not in keep:
            spec.delete(tendon)
    for sensor in list(spec.sensors):
        spec.delete(sensor)
    # Fingertip force/torque at the distal body's origin (the original's force sensors, identity pose).
    for prefix in HAND_PREFIXES:
        for tip in FINGERTIPS:
            body = spec.body(f"{prefix}robot0:{tip}")
            site = body.add_site(name=f"{prefix}ft_{tip}", pos=[0, 0, 0], size=[0.001, 0.001, 0.001])
            spec.add_sensor(
                name=f"{prefix}force_{tip}",
                type=mujoco.mjtSensor.mjSENS_FORCE,
                objtype=mujoco.mjtObj.mjOBJ_SITE,
                objname=site.name,
            )
            spec.add_sensor(
                name=f"{prefix}torque_{tip}",
                type=mujoco.mjtSensor.mjSENS_TORQUE,
                objtype=mujoco.mjtObj.mjOBJ_SITE,
                objname=site.name,
            )
    return spec


def set_free_base_damping(model: mujoco.MjModel, task: TaskSpec) -> None:
    """Damping of the emulated free base, scaled by the hand's mass and inertia.

    PhysX damps a body's velocity at rate 100/s (force = m * 100 * v); a MuJoCo joint damping is a plain
    coefficient, so the slides get 100 x hand mass and the ball 100 x the hand's rotational inertia about
    the mount (mean of its principal values).
    """
    if not task.free_base:
        return
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for prefix in HAND_PREFIXES:
        mount_id = model.body(f"{prefix}robot0:hand mount").id
        mass = float(model.body_subtreemass[mount_id])
        ball = model.joint(f"{prefix}base_ball")
        dof = ball.dofadr[0]
        # Diagonal of the joint-space inertia at the ball's three dofs = rotational inertia about the mount.
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, full, data.qM)
        inertia = float(np.mean(np.diag(full)[dof : dof + 3]))
        for axis_name in "xyz":
            model.dof_damping[model.joint(f"{prefix}base_slide_{axis_name}").dofadr[0]] = (
                FREE_BASE_DAMPING * mass
            )
        model.dof_damping[dof : dof + 3] = FREE_BASE_DAMPING * inertia


@functools.cache
def build_model(task: TaskSpec) -> mujoco.MjModel:
    """The compiled scene, built once per task and shared by every vector env of it (treat as read-only)."""
    model = build_spec(task).compile()
    set_free_base_damping(model, task)
    return model
