"""The original tasks' math, as pure numpy functions over a batch of environments.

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
    rot_dist = rotation_distance(object_rot, goal_rot)
    return np.exp(-0.2 * (goal_dist * dist_reward_scale + rot_dist)), goal_dist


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
    right_dist = finger_distance(right_handle, right_tips)
    left_dist = finger_distance(left_handle, left_tips)
    gap = np.abs(right_handle[:, 1] - left_handle[:, 1])
    near = (right_dist < DOOR_NEAR_DISTANCE) & (left_dist < DOOR_NEAR_DISTANCE)
    progress = 2.0 * gap if opens else 1.0 - 2.0 * gap
    reward = reward_offset - right_dist - left_dist + np.where(near, progress, 0.0)
    succeeded = gap > DOOR_SUCCESS_GAP if opens else gap < DOOR_SUCCESS_GAP
    return reward, succeeded, right_dist, left_dist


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
    right_dist = finger_distance(block1, right_tips)
    left_dist = finger_distance(block2, left_tips)
    near = (right_dist < STACK_NEAR_DISTANCE) & (left_dist < STACK_NEAR_DISTANCE)
    lift = np.where(near, (0.24 - top_dist - base_dist) * 2.0, 0.0)
    stacked = (base_dist < STACK_REACH) & (top_dist < STACK_REACH)
    stack = np.where(stacked, (STACK_HEIGHT - np.abs(top[..., 2] - block2[:, 2])) * 50.0, 0.0)
    return 1.5 - right_dist - left_dist + lift + stack, stack, right_dist, left_dist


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
    right_dist = finger_distance(cap_point, right_tips)
    left_dist = finger_distance(body_point, left_tips)
    apart = np.linalg.norm(cap_point - body_point, axis=-1)
    near = (right_dist < PEN_NEAR_DISTANCE) & (left_dist < PEN_NEAR_DISTANCE)
    reward = np.exp(-10.0 * right_dist) + np.exp(-10.0 * left_dist) + np.where(near, 5.0 * apart - 0.8, 0.0)
    return reward, apart > PEN_OPEN_DISTANCE, right_dist, left_dist
