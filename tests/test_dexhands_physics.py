"""Physical plausibility of the MuJoCo Shadow Hand ports: gravity, a scripted throw, the damped free base,
the door on its hinges, the blocks stacking, the pen's cap coming off."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from test_dexhands import (
    BLOCK_STACK,
    CLOSE_INWARD,
    OPEN_INWARD,
    OPEN_OUTWARD,
    OVER,
    PEN,
    UNDERARM,
    place_egg,
    still_actions,
)

from madpo.envs.dexhands import DexHandsVecEnv
from madpo.envs.dexhands.blocks import block_stack_reward
from madpo.envs.dexhands.doors import DOOR_LEAVES
from madpo.envs.dexhands.pen import pen_reward
from madpo.envs.dexhands.scene import CONTROL_DT, FREE_BASE_DAMPING, HAND_PREFIXES

GRAVITY = 9.81

# A bang-bang throw for the throwing hand (actions -1/+1 per actuator, 4 phases switching at steps 17, 32,
# 38) and a two-posture catch for the receiving hand (switching at step 32), found by random search from
# the original start pose without reset noise.
THROW_PHASES = (
    "00100000011000000101",
    "11001011110100100001",
    "00111000000000111000",
    "11111011110010010110",
)
THROW_SWITCH_STEPS = (17, 32, 38)
CATCH_POSTURES = ("01101101010111001111", "11001100001101100110")
CATCH_SWITCH_STEP = 32


def _bits(text: str) -> np.ndarray:
    return 2.0 * np.array([int(c) for c in text]) - 1.0


def _in_receiving_hand(egg: np.ndarray) -> np.ndarray:
    """Over the receiving hand, from its palm (y -0.71) to its fingertips (y -0.52), at palm height."""
    x, y, z = egg[:, 0], egg[:, 1], egg[:, 2]
    return (np.abs(x) < 0.1) & (y < -0.52) & (y > -0.75) & (z > 0.45) & (z < 0.65)


def test_egg_falls_freely_where_no_hand_is_under_it_and_ends_the_episode() -> None:
    venv = DexHandsVecEnv(OVER, n_envs=1, seed=0)
    venv.reset()
    start = np.array([0.35, -0.39, 0.54])  # beside the open hand
    place_egg(venv, 0, start)
    for step_index in range(1, 40):
        step = venv.step(still_actions(venv))
        t = step_index * CONTROL_DT
        if step.terminated[0]:
            break
        z = venv.datas[0].xpos[venv._egg_body][2]
        # Semi-implicit Euler at 120 Hz lags the exact parabola by g*t*dt/2; the egg's joint damping is tiny.
        assert z == pytest.approx(start[2] - 0.5 * GRAVITY * t * t, abs=0.5 * GRAVITY * t / 120 + 2e-3)
    # It crosses the original's reset height 0.2 m when the free fall says it should.
    expected = int(np.ceil(np.sqrt(2 * (start[2] - 0.2) / GRAVITY) / CONTROL_DT))
    assert step.terminated[0] and abs(step_index - expected) <= 1
    assert step.episodes == [(0, step.episodes[0][1], step_index)]


def test_egg_rests_on_the_still_palm() -> None:
    venv = DexHandsVecEnv(OVER, n_envs=4, seed=2)
    venv.reset()
    for _ in range(60):
        step = venv.step(still_actions(venv))
    assert not step.terminated.any()
    egg = np.array([d.xpos[venv._egg_body] for d in venv.datas])
    palm = np.array([d.xpos[venv._palm_bodies[0]] for d in venv.datas])
    assert (egg[:, 2] > palm[:, 2]).all() and (np.abs(egg[:, 1] - palm[:, 1]) < 0.15).all()


def test_scripted_throw_reaches_the_receiving_hand_in_some_runs() -> None:
    n = 16
    venv = DexHandsVecEnv(OVER, n_envs=n, seed=0)
    venv.reset()
    still = still_actions(venv)
    reached = np.zeros(n, dtype=bool)
    reached_still = np.zeros(n, dtype=bool)
    control = DexHandsVecEnv(OVER, n_envs=n, seed=0)
    control.reset()
    for k in range(venv.max_episode_steps - 1):
        phase = int(np.searchsorted(THROW_SWITCH_STEPS, k, side="right"))
        throw = np.tile(_bits(THROW_PHASES[phase]), (n, 1))
        catch = np.tile(_bits(CATCH_POSTURES[int(k >= CATCH_SWITCH_STEP)]), (n, 1))
        venv.step([throw, catch])
        control.step(still)
        reached |= _in_receiving_hand(np.array([d.xpos[venv._egg_body] for d in venv.datas]))
        reached_still |= _in_receiving_hand(np.array([d.xpos[control._egg_body] for d in control.datas]))
    # Reset noise (egg position and orientation, finger joints) makes the throw land in some runs, not all.
    assert 1 <= reached.sum() < n
    assert not reached_still.any()


def test_free_base_moves_at_the_damped_terminal_velocity() -> None:
    venv = DexHandsVecEnv(UNDERARM, n_envs=1, seed=0)
    venv.reset()
    push = still_actions(venv)
    # A force along hand 0's forearm (fingers point -y), so it translates without turning the hand.
    push[0][:, 1] = -0.2
    mount = venv._mount_bodies[0]
    y = [venv.datas[0].xpos[mount][1]]
    for _ in range(6):
        venv.step(push)
        y.append(venv.datas[0].xpos[mount][1])
    mass = venv.model.body_subtreemass[mount]
    force = 0.2 * CONTROL_DT * venv.task.transition_scale * 1e5
    terminal = force / (FREE_BASE_DAMPING * mass)  # PhysX damping: dv/dt = F/m - 100 v
    speed = -(y[-1] - y[-2]) / CONTROL_DT
    assert speed == pytest.approx(terminal, rel=0.1)


# ----------------------------------------------------------------------------------------------- doors
def _run_physics(venv: DexHandsVecEnv, seconds: float) -> None:
    """Advance copy 0's physics alone (no task resets) with the ctrl and xfrc_applied it holds."""
    mujoco.mj_step(venv.model, venv.datas[0], int(round(seconds / venv.model.opt.timestep)))


def _push_leaves(venv: DexHandsVecEnv, newtons: float) -> None:
    """A force on each leaf's centre of mass, square to its hinge: positive opens, negative closes."""
    d = venv.datas[0]
    for leaf, body in zip(DOOR_LEAVES, venv._leaf_bodies, strict=True):
        joint = venv.model.joint(f"door/{leaf.name}_hinge").id
        tangent = np.cross(d.xaxis[joint], d.xipos[body] - d.xanchor[joint])
        d.xfrc_applied[body, :3] = newtons * tangent / np.linalg.norm(tangent)


@pytest.mark.parametrize("name", [OPEN_OUTWARD, OPEN_INWARD])
def test_a_pushed_leaf_swings_on_its_hinge_and_stops_at_each_limit(name: str) -> None:
    venv = DexHandsVecEnv(name, n_envs=1, seed=0)
    venv.reset()
    d = venv.datas[0]
    for prefix in HAND_PREFIXES:  # both hands lifted 1 m, above the door, out of the leaves' way
        d.qpos[venv.model.joint(f"{prefix}base_slide_z").qposadr[0]] = 1.0
    for newtons, limit in ((20.0, np.pi / 2), (-20.0, 0.0)):
        angles = []
        for _ in range(20):  # 2 s, the push re-aimed every 0.1 s as the leaf turns
            _push_leaves(venv, newtons)
            _run_physics(venv, 0.1)
            angles.append(d.qpos[venv._hinge_qpos].copy())
        swing = np.diff(np.array(angles[:4]), axis=0) * np.sign(newtons)
        assert (swing > 0.01).all()  # both leaves turn the way they are pushed
        np.testing.assert_allclose(angles[-10:], limit, atol=0.01)  # then rest at the limit, not past it
        mujoco.mj_forward(venv.model, d)
        venv._gather([0])
        right, left = venv.handles()
        gap = abs(right[0, 1] - left[0, 1])  # the original's handles: about 0.07 m apart closed, > 0.5 open
        assert gap > 0.5 if limit else gap < 0.1


@pytest.mark.parametrize(
    ("name", "moves"), [(OPEN_OUTWARD, True), (OPEN_INWARD, False), (CLOSE_INWARD, True)]
)
def test_hands_driven_at_the_door_push_it_open_outward_shut_inward_and_cannot_open_it_inward(
    name: str, moves: bool
) -> None:
    venv = DexHandsVecEnv(name, n_envs=1, seed=0)
    venv.reset()
    start = venv.hinge_angles()[0].copy()
    # Fingers at mid-range (actions 0) and a forearm force towards the door (-x): the hands advance at
    # about 0.1 m/s, their fingertips leading.
    push = [np.zeros((1, 26)) for _ in range(2)]
    for actions in push:
        actions[:, 0] = -0.1
    for _ in range(200):
        step = venv.step(push)
        assert not step.terminated[0]  # the fingertips stay near their handles
        if venv.successes[0]:
            break
    turned = np.abs(venv.hinge_angles()[0] - start)
    if moves:  # opened past or closed below the original's 0.5 m handle gap
        assert venv.successes[0] and (turned > 0.5).all()
    else:  # the inward door opens towards the hands: pushing holds it against its closed limit
        assert not venv.successes[0] and (turned < 0.01).all()


# ----------------------------------------------------------------------------------------------- blocks
@pytest.mark.parametrize(("offset", "stacks"), [(0.0, True), (0.04, False)])
def test_a_block_placed_on_the_other_stays_stacked_and_one_placed_off_its_edge_falls(
    offset: float, stacks: bool
) -> None:
    venv = DexHandsVecEnv(BLOCK_STACK, n_envs=1, seed=0)
    venv.reset()
    d = venv.datas[0]
    # Block 1 at the stack's base in the middle of the table, block 2 released 1 mm above it, `offset` aside.
    for qpos, pos in zip(venv._block_qpos, ([0.0, 0.0, 0.625], [offset, 0.0, 0.676]), strict=True):
        d.qpos[qpos : qpos + 3] = pos
    _run_physics(venv, 1.5)
    block1, block2 = (d.xpos[b].copy() for b in venv._block_bodies)
    np.testing.assert_allclose(block1, [0.0, 0.0, 0.625], atol=2e-3)  # resting on the table (top 0.6)
    if stacks:
        np.testing.assert_allclose(block2, [0.0, 0.0, 0.675], atol=2e-3)
    else:  # its centre of mass is past block 1's edge (2.5 cm): it tips off, down beside block 1
        assert block2[2] < 0.65 and block2[0] > 0.025
    tips = [np.zeros((1, 5, 3))] * 2  # the stack term does not depend on the hands
    _, stack, _, _ = block_stack_reward(block1[None], block2[None], *tips, np.array([0.0, 0.1, 0.625]))
    assert (stack[0] > 1.0) == stacks  # the original's success


# ----------------------------------------------------------------------------------------------- pen
def test_the_pen_rests_on_the_table_and_its_cap_pulls_off_up_to_its_limit() -> None:
    venv = DexHandsVecEnv(PEN, n_envs=1, seed=0)
    venv.reset()
    m, d = venv.model, venv.datas[0]
    _run_physics(venv, 1.0)  # the original's start sinks the pen's axis into the table top: it rises out
    axis_height = d.xpos[venv._pen_body][2]
    assert 0.6 + 0.009 < axis_height < 0.6 + 0.014 and abs(d.qpos[venv._cap_qpos]) < 1e-3  # cap still on
    # 1 N on the cap along its slide, 1 N the other way on the body (more than the table's friction).
    slide = m.joint("pen/cap_slide").id
    openings = []
    for _ in range(16):
        d.xfrc_applied[venv._pen_cap, :3] = 1.0 * d.xaxis[slide]
        d.xfrc_applied[venv._pen_body, :3] = -1.0 * d.xaxis[slide]
        _run_physics(venv, 0.05)
        openings.append(d.qpos[venv._cap_qpos])
    assert (np.diff(openings[:4]) > 0.005).all()  # it slides off
    np.testing.assert_allclose(openings[-4:], 0.492, atol=0.003)  # and stops at the URDF's limit, not past it
    mujoco.mj_forward(m, d)
    venv._gather([0])
    cap, body = venv.handles()
    tips = [np.zeros((1, 5, 3))] * 2  # the success does not depend on the hands
    assert pen_reward(cap, body, *tips)[1][0]  # the original's success: handle points > 0.3 apart
