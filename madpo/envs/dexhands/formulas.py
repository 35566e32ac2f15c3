"""The math every task kind shares (quaternions, joint scaling, points on bodies, fingertip distances), as
pure numpy functions over a batch of environments; each kind's own reward is in its module.

Quaternions here are (x, y, z, w), Isaac Gym's order, because the observations carry them in that order.
"""

from __future__ import annotations

import numpy as np


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) xyzw quaternions."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_from_angle_axis(angle: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(n,) angles about a fixed unit axis (3,) -> (n, 4) xyzw."""
    half = np.asarray(angle, dtype=np.float64)[..., None] / 2.0
    return np.concatenate([np.sin(half) * axis, np.cos(half)], axis=-1)


def randomize_rotation(rand0: np.ndarray, rand1: np.ndarray) -> np.ndarray:
    """The original's random orientation: rotate rand0*pi about x, then rand1*pi about y."""
    return quat_mul(
        quat_from_angle_axis(rand0 * np.pi, np.array([1.0, 0.0, 0.0])),
        quat_from_angle_axis(rand1 * np.pi, np.array([0.0, 1.0, 0.0])),
    )


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def euler_xyz(q: np.ndarray) -> np.ndarray:
    """Isaac Gym's get_euler_xyz of (..., 4) xyzw quaternions: roll, pitch, yaw, each wrapped to [0, 2 pi)."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sinp = 2.0 * (w * y - z * x)
    pitch = np.where(np.abs(sinp) >= 1.0, np.copysign(np.pi / 2.0, sinp), np.arcsin(np.clip(sinp, -1.0, 1.0)))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1) % (2.0 * np.pi)


def unscale(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Joint positions mapped from [lower, upper] to [-1, 1]."""
    return (2.0 * x - upper - lower) / (upper - lower)


def scale(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Actions mapped from [-1, 1] to [lower, upper] (absolute joint targets)."""
    return 0.5 * (x + 1.0) * (upper - lower) + lower


def rotation_distance(object_rot: np.ndarray, goal_rot: np.ndarray) -> np.ndarray:
    """2 asin(min(1, |vec(q_obj * conj(q_goal))|)), the original's orientation error in radians."""
    diff = quat_mul(object_rot, quat_conjugate(goal_rot))
    return 2.0 * np.arcsin(np.minimum(np.linalg.norm(diff[..., :3], axis=-1), 1.0))


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross of (..., 3) vectors, broadcasting: the same products and differences in the same order, so
    bit-identical (tests/test_dexhands.py), without np.cross's axis handling, which cost a fifth of a
    door task's step (about 25 small calls a step)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def quat_apply(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate (..., 3) vectors by (..., 4) xyzw quaternions (Isaac Gym's quat_apply)."""
    vec, w = q[..., :3], q[..., 3:]
    t = 2.0 * cross3(vec, v)
    return v + w * t + cross3(vec, t)


def offset_point(pos: np.ndarray, rot: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The point at `offset` in the frames at (..., 3) positions and (..., 4) xyzw orientations."""
    return pos + quat_apply(rot, np.broadcast_to(offset, pos.shape))


def finger_distance(target: np.ndarray, tips: np.ndarray) -> np.ndarray:
    """Sum over the five fingertip points [n, 5, 3] of their distances to a target point [n, 3]."""
    return np.linalg.norm(tips - target[:, None, :], axis=-1).sum(axis=-1)
