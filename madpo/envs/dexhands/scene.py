"""What every Bi-DexHands scene shares, built with mujoco.MjSpec from gymnasium-robotics' Shadow Hand model.

Nothing here is XML: the hand (`robot0:hand mount` subtree with its actuators, contact pairs and the four
coupling tendons) is read from the package's own `manipulate_egg.xml` and attached twice at the poses of the
original Isaac Gym tasks (PKU-MARL/DexterousHands). `TaskSpec` is what every task has; each kind of task
(eggs.py, doors.py, blocks.py, pen.py) subclasses it with its own fields and `add_objects`, the builder of
its objects. See DIFFERENCES.md for what differs from the original and why.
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
FINGERTIPS = ("ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal")
# The four tendons DexterousHands keeps (it tunes them: limit stiffness 30, damping 0.1); the other
# 40 fixed tendons of the OpenAI model only duplicate joint limits and are dropped, as there.
COUPLING_TENDONS = ("T_FFJ1c", "T_MFJ1c", "T_RFJ1c", "T_LFJ1c")
# PhysX linear/angular damping of the free-floating hands (asset options linear/angular_damping = 100).
FREE_BASE_DAMPING = 100.0
TABLE_SIZE = (0.5, 1.0, 0.6)  # the original's table box (BlockStack, Pen), centred below its top at z 0.6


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
    """What every task has: the two hands, their control, the episode length (original task file and cfg).

    A kind of task subclasses it with the fields of its objects and implements `add_objects`."""

    name: str
    free_base: bool  # hands driven by forearm forces/torques (26 actions) instead of fixed (20 actions)
    hand_pos: tuple[tuple[float, float, float], tuple[float, float, float]]
    hand_euler_zyx: tuple[tuple[float, float, float], tuple[float, float, float]]  # (roll, pitch, yaw)
    episode_length: int
    reset_dof_pos_noise: float
    transition_scale: float = 0.0
    orientation_scale: float = 0.0

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        """Add the task's objects to the scene, after the hands (build_spec)."""
        raise NotImplementedError


@dataclass(frozen=True)
class Box:
    """An axis-aligned box by its corners, in the coordinates of the frame it is given in."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


def add_box(body: mujoco.MjsBody, box: Box, origin: np.ndarray, name: str, **attributes: object) -> None:
    """A box geom with corners `box`, in a body whose frame sits at `origin` of the boxes' frame."""
    lo, hi = np.asarray(box.lo), np.asarray(box.hi)
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=((lo + hi) / 2 - origin).tolist(),
        size=((hi - lo) / 2).tolist(),
        **attributes,
    )


def hand_asset_dir() -> Path:
    """gymnasium-robotics' Shadow Hand assets, found without importing the package (its import prints)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError(
            "gymnasium-robotics is not installed; the MuJoCo Shadow Hand tasks need its hand model"
        )
    return Path(spec.submodule_search_locations[0]) / "envs" / "assets" / "hand"


def source_spec() -> mujoco.MjSpec:
    """The hand model's file (hands and egg) as a spec to attach parts of."""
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


def build_spec(task: TaskSpec) -> mujoco.MjSpec:
    """The task's scene: floor, two hands, and the task's objects (its kind's `add_objects`)."""
    spec = mujoco.MjSpec()
    spec.modelname = task.name
    spec.option.timestep = CONTROL_DT / SUBSTEPS
    # Implicit joint damping keeps the light finger links (armature 1e-3, damping 0.1) and the heavily
    # damped free base stable at the original's 120 Hz physics rate.
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1])

    for hand_index, prefix in enumerate(HAND_PREFIXES):
        source = source_spec()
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

    task.add_objects(spec)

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
