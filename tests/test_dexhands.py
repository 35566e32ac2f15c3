"""The MuJoCo ports of the Bi-DexHands tasks: scene, interface, formulas, resets, determinism, bad input."""

from __future__ import annotations

import pickle
from pathlib import Path

import mujoco
import numpy as np
import pytest

from madpo.config import compose_config
from madpo.envs import ScenarioError, make_vec_env
from madpo.envs.catalog import MUJOCO_DEXHANDS_SCENARIOS
from madpo.envs.dexhands import SCENARIOS, TASKS, DexHandsVecEnv, formulas
from madpo.envs.dexhands.blocks import BLOCK_PREFIXES, block_stack_reward
from madpo.envs.dexhands.doors import DOOR_LEAVES, DoorVecEnv, door_reward
from madpo.envs.dexhands.eggs import hand_reward
from madpo.envs.dexhands.pen import pen_reward
from madpo.envs.dexhands.scene import COUPLING_TENDONS, HAND_PREFIXES, build_model, hand_asset_dir

(
    OVER,
    UNDERARM,
    ABREAST,
    OPEN_INWARD,
    OPEN_OUTWARD,
    CLOSE_INWARD,
    CLOSE_OUTWARD,
    BLOCK_STACK,
    PEN,
    OVER2UNDERARM,
) = MUJOCO_DEXHANDS_SCENARIOS
THROW_TASKS = (OVER, UNDERARM, ABREAST)  # the egg starts on the throwing palm
EGG_TASKS = (*THROW_TASKS, OVER2UNDERARM)
DOORS = (OPEN_INWARD, OPEN_OUTWARD, CLOSE_INWARD, CLOSE_OUTWARD)
# (state dim, agent obs dim, action dim per agent) of the original tasks' full_state observations
# (BlockStack's buffer is 428 wide, its last 4 entries never written: see DIFFERENCES.md).
DIMS = {OVER: (398, 211, 20), UNDERARM: (422, 223, 26), ABREAST: (422, 223, 26)}
DIMS |= {OVER2UNDERARM: (422, 223, 26), BLOCK_STACK: (424, 225, 26), PEN: (417, 218, 26)}
DIMS |= {door: (417, 218, 26) for door in DOORS}
# Paper Table 4 (lambda, sigma) of the corresponding Isaac Gym task.
TABLE_4 = {OVER: (0.2, 500.0), UNDERARM: (0.2, 1000.0), ABREAST: (0.2, 1000.0), OVER2UNDERARM: (0.2, 1000.0)}
TABLE_4 |= {
    OPEN_INWARD: (0.5, 500.0),
    CLOSE_INWARD: (0.5, 500.0),
    BLOCK_STACK: (0.2, 500.0),
    PEN: (0.2, 500.0),
}
TABLE_4 |= {OPEN_OUTWARD: (0.5, 1000.0), CLOSE_OUTWARD: (0.5, 1000.0)}


def still_actions(venv: DexHandsVecEnv) -> list[np.ndarray]:
    """Actions that hold every joint at 0 rad (or its nearest limit) and apply no base force."""
    target = np.clip(0.0, venv._target_lower, venv._target_upper)
    fingers = 2.0 * (target - venv._target_lower) / (venv._target_upper - venv._target_lower) - 1.0
    base = np.zeros(6) if venv.task.free_base else np.zeros(0)
    return [np.tile(np.r_[base, fingers], (venv.n_envs, 1)) for _ in range(2)]


def place_egg(venv: DexHandsVecEnv, i: int, pos: np.ndarray, quat_xyzw: np.ndarray | None = None) -> None:
    """Put copy i's egg at rest at `pos` (and orientation), as a hand-made state."""
    d = venv.datas[i]
    qpos = venv._egg_qpos
    d.qpos[qpos : qpos + 3] = pos
    if quat_xyzw is not None:
        d.qpos[qpos + 3 : qpos + 7] = formulas.xyzw_to_wxyz(np.asarray(quat_xyzw, dtype=float))
    dof = venv.model.jnt_dofadr[venv.model.body_jntadr[venv._egg_body]]
    d.qvel[dof : dof + 6] = 0.0
    mujoco.mj_forward(venv.model, d)


# ----------------------------------------------------------------------------------------------- catalog
def test_catalog_config_and_package_agree() -> None:
    assert tuple(SCENARIOS) == MUJOCO_DEXHANDS_SCENARIOS
    for name in SCENARIOS:
        for algo in ("happo", "mappo", "hatrpo", "a2po", "madpo"):
            cfg = compose_config([f"algo={algo}", f"env={name}"])
            assert cfg.env.max_episode_steps == TASKS[name].episode_length
            assert list(cfg.train.hidden) == [256, 256, 256]
            assert (cfg.train.actor_lr, cfg.train.critic_lr, cfg.train.clip) == (5e-4, 5e-4, 0.2)
        cfg = compose_config(["algo=madpo", f"env={name}"])
        assert (cfg.algo.lam, cfg.algo.sigma) == TABLE_4[name]


def test_isaac_names_keep_their_error_and_unknown_names_fail() -> None:
    with pytest.raises(ScenarioError, match="needs Isaac Gym"):
        make_vec_env("ShadowHandOver")
    with pytest.raises(ScenarioError, match="unknown scenario 'MuJoCo-ShadowHandPushBlock'"):
        make_vec_env("MuJoCo-ShadowHandPushBlock")  # a Bi-DexHands task outside the paper, not ported
    with pytest.raises(ValueError, match="unknown MuJoCo Shadow Hand task"):
        DexHandsVecEnv("ShadowHandOver")


# ----------------------------------------------------------------------------------------------- scene
@pytest.mark.parametrize("name", EGG_TASKS)
def test_scene_is_the_installed_hand_twice_with_coupling_tendons(name: str) -> None:
    model = build_model(TASKS[name])
    source = mujoco.MjSpec.from_file(str(hand_asset_dir() / "manipulate_egg.xml")).compile()
    assert model.nu == 2 * source.nu == 40
    for prefix in HAND_PREFIXES:
        for a in range(source.nu):
            mine = model.actuator(prefix + source.actuator(a).name)
            np.testing.assert_array_equal(mine.gainprm[:1], source.actuator_gainprm[a, :1])  # kp 1 / 5
            np.testing.assert_array_equal(mine.forcerange, source.actuator_forcerange[a])
    tendons = sorted(model.tendon(t).name for t in range(model.ntendon))
    assert tendons == sorted(f"{p}robot0:{t}" for p in HAND_PREFIXES for t in COUPLING_TENDONS)
    assert model.opt.timestep == pytest.approx(1.0 / 120.0)
    egg = model.body("egg/object").id
    assert model.body_mass[egg] == pytest.approx(500.0 * 4.0 / 3.0 * np.pi * 0.03 * 0.03 * 0.04)
    hands = [b for b in range(model.nbody) if model.body(b).name.startswith(HAND_PREFIXES)]
    assert (model.body_gravcomp[hands] == 1.0).all() and model.body_gravcomp[egg] == 0.0


@pytest.mark.parametrize("name", THROW_TASKS)
def test_start_poses_put_the_egg_on_the_throwing_palm(name: str) -> None:
    venv = DexHandsVecEnv(name, n_envs=1, seed=0)
    venv.reset()
    task, d = venv.task, venv.datas[0]
    np.testing.assert_allclose(venv._goal_pos[0], np.add(task.object_start, task.goal_offset))
    palm = d.xpos[venv._palm_bodies[0]]
    egg = d.xpos[venv._egg_body]
    assert np.linalg.norm((egg - palm)[:2]) < 0.11 and 0.0 < egg[2] - palm[2] < 0.06
    for h in range(2):
        np.testing.assert_allclose(d.xpos[venv._mount_bodies[h]], task.hand_pos[h], atol=1e-9)
    if task.free_base:  # the emulated free base translates along the world axes
        slides = [venv.model.joint(f"{p}base_slide_{a}").id for p in HAND_PREFIXES for a in "xyz"]
        np.testing.assert_allclose(d.xaxis[slides], np.vstack([np.eye(3), np.eye(3)]), atol=1e-9)
    if task.palm_anchors is not None:  # else every CatchAbreast episode would end at its first step
        drift = np.linalg.norm(d.xpos[venv._palm_bodies] - np.asarray(task.palm_anchors), axis=1)
        assert (drift < 0.03).all()


# ----------------------------------------------------------------------------------------------- interface
@pytest.mark.parametrize("name", SCENARIOS)
def test_dims_and_local_obs_are_own_hand_block_plus_task_tail(name: str) -> None:
    state_dim, agent_dim, act_dim = DIMS[name]
    venv = make_vec_env(
        name, n_envs=3, obs_mode="local", seed=1, max_episode_steps=TASKS[name].episode_length
    )
    assert (venv.n_agents, venv.state_dim, venv.obs_dims, venv.act_dims) == (
        2,
        state_dim,
        [agent_dim] * 2,
        [act_dim] * 2,
    )
    assert [len(n) for n in venv.agent_joint_names] == [act_dim, act_dim]
    assert all(
        (lo == -1).all() and (hi == 1).all() for lo, hi in zip(venv.act_low, venv.act_high, strict=True)
    )
    obs, state = venv.reset()
    step = venv.step([np.random.default_rng(0).uniform(-1, 1, (3, act_dim)) for _ in range(2)])
    for o, s in ((obs, state), (step.obs, step.state)):
        assert s.shape == (3, state_dim) and s.dtype == np.float32
        assert np.abs(s).max() <= 5.0  # the original's clip_obs
        hand = venv.hand_obs_dim
        np.testing.assert_array_equal(o[0], np.concatenate([s[:, :hand], s[:, 2 * hand :]], axis=1))
        np.testing.assert_array_equal(o[1], np.concatenate([s[:, hand : 2 * hand], s[:, 2 * hand :]], axis=1))
    # The last action block of each hand is that hand's clipped action.
    actions = [np.full((3, act_dim), 0.5), np.full((3, act_dim), 7.0)]
    step = venv.step(actions)
    hand = venv.hand_obs_dim
    np.testing.assert_allclose(step.state[:, hand - act_dim : hand], 0.5)
    np.testing.assert_allclose(step.state[:, 2 * hand - act_dim : 2 * hand], 1.0)


def test_global_obs_is_full_state_plus_agent_id() -> None:
    venv = DexHandsVecEnv(OVER, n_envs=2, obs_mode="global", seed=0)
    obs, state = venv.reset()
    assert venv.obs_dims == [400, 400]
    for k in range(2):
        np.testing.assert_array_equal(obs[k][:, :398], state)
        np.testing.assert_array_equal(obs[k][:, 398:], np.tile(np.eye(2)[k], (2, 1)))


def test_actions_beyond_one_act_as_clipped() -> None:
    a, b = DexHandsVecEnv(UNDERARM, n_envs=2, seed=4), DexHandsVecEnv(UNDERARM, n_envs=2, seed=4)
    a.reset(), b.reset()
    rng = np.random.default_rng(0)
    for _ in range(5):
        big = [rng.uniform(-3, 3, (2, 26)) for _ in range(2)]
        sa, sb = a.step(big), b.step([np.clip(x, -1, 1) for x in big])
        np.testing.assert_array_equal(sa.reward, sb.reward)
        np.testing.assert_array_equal(sa.obs[0][:, :-50], sb.obs[0][:, :-50])  # all but the action echo


def test_actions_become_absolute_targets_and_world_frame_forearm_forces() -> None:
    venv = DexHandsVecEnv(UNDERARM, n_envs=2, seed=0)
    venv.reset()
    actions = [np.random.default_rng(k).uniform(-1, 1, (2, 26)) for k in range(2)]
    ctrl, xfrc = venv.to_controls(actions)
    venv.step(actions)
    for i, d in enumerate(venv.datas):
        np.testing.assert_array_equal(d.ctrl, ctrl[i])
        np.testing.assert_array_equal(d.xfrc_applied, xfrc[i])
    for h, prefix in enumerate(HAND_PREFIXES):
        a = actions[h][0]
        forearm = venv.model.body(f"{prefix}robot0:forearm").id
        # The original: force = a * dt * transition_scale * 1e5, torque = a * dt * orientation_scale * 1e3.
        np.testing.assert_allclose(xfrc[0, forearm], np.r_[a[:3] * 0.05 * 1e5, a[3:6] * 0.5 * 1e3] / 60.0)
        for k, actuator in enumerate(venv._actuator_ids[h]):
            lo, hi = venv.model.jnt_range[venv.model.actuator_trnid[actuator, 0]]
            assert ctrl[0, actuator] == pytest.approx(lo + (a[6 + k] + 1.0) / 2.0 * (hi - lo))
    assert np.count_nonzero(np.abs(xfrc[0]).sum(axis=1)) == 2  # only the two forearms are pushed


# ----------------------------------------------------------------------------------------------- formulas
def test_reward_and_rotation_distance_on_hand_computed_states() -> None:
    goal_pos, goal_rot = np.array([[0.0, -0.64, 0.54]]), np.array([[0.0, 0.0, 0.0, 1.0]])
    quarter_turn_x = np.array([[np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4)]])
    reward, dist = hand_reward(goal_pos + [0.0, 0.02, 0.0], quarter_turn_x, goal_pos, goal_rot, 50.0)
    assert dist[0] == pytest.approx(0.02)
    assert reward[0] == pytest.approx(np.exp(-0.2 * (50 * 0.02 + np.pi / 2)))  # 0.59799...
    reward, _ = hand_reward(goal_pos, goal_rot, goal_pos, goal_rot, 50.0)
    assert reward[0] == pytest.approx(1.0)
    # Half a turn about y = pi away; q and -q are the same rotation.
    half_turn_y = np.array([[0.0, 1.0, 0.0, 0.0]])
    assert formulas.rotation_distance(half_turn_y, goal_rot)[0] == pytest.approx(np.pi)
    assert formulas.rotation_distance(-quarter_turn_x, quarter_turn_x)[0] == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(formulas.euler_xyz(quarter_turn_x)[0], [np.pi / 2, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(
        formulas.euler_xyz(np.array([[0.0, 0.0, -np.sin(0.25), np.cos(0.25)]]))[0], [0, 0, 2 * np.pi - 0.5]
    )


def test_step_reward_and_sticky_success_follow_the_formula() -> None:
    venv = DexHandsVecEnv(OVER, n_envs=2, seed=3)
    venv.reset()
    goal = venv._goal_pos[0]
    place_egg(
        venv, 0, goal + [0.0, 0.0, 0.01], venv._goal_rot[0]
    )  # about 1 cm from the goal, rotation matched
    place_egg(venv, 1, goal + [0.0, 0.0, 0.06], venv._goal_rot[1])  # 6 cm off: no success
    step = venv.step(still_actions(venv))
    egg_pos = np.array([d.xpos[venv._egg_body] for d in venv.datas])
    egg_rot = formulas.wxyz_to_xyzw(np.array([d.xquat[venv._egg_body] for d in venv.datas]))
    expected, dist = hand_reward(egg_pos, egg_rot, venv._goal_pos, venv._goal_rot, 50.0)
    np.testing.assert_allclose(step.reward, expected, rtol=1e-6)
    assert dist[0] < 0.03 < dist[1]
    assert venv.successes.tolist() == [True, False]
    place_egg(venv, 0, goal + [0.0, 0.0, 0.2])  # moving away keeps the episode's success
    venv.step(still_actions(venv))
    assert venv.successes[0]


# ----------------------------------------------------------------------------------------------- resets
def test_time_limit_truncates_at_the_episode_length() -> None:
    venv = DexHandsVecEnv(OVER, n_envs=2, seed=0)
    venv.reset()
    for t in range(1, 76):
        step = venv.step(still_actions(venv))
        assert not step.terminated.any(), f"the egg fell off the still hand at step {t}"
        assert step.truncated.all() == (t == 75)
    assert sorted(length for _, _, length in step.episodes) == [75, 75]
    assert [i for i, _, _ in sorted(step.episodes)] == [0, 1]
    returns = dict((i, r) for i, r, _ in step.episodes)
    assert all(0.0 < r < 75.0 for r in returns.values())
    assert (venv._progress == 0).all()  # both copies restarted


@pytest.mark.parametrize(
    ("name", "height", "drops"), [(OVER, 0.15, True), (UNDERARM, 0.15, False), (UNDERARM, 0.05, True)]
)
def test_egg_drop_terminates_below_the_task_threshold(name: str, height: float, drops: bool) -> None:
    venv = DexHandsVecEnv(name, n_envs=2, seed=0)
    venv.reset()
    place_egg(venv, 1, np.array([0.3, -0.4, height]))
    step = venv.step(still_actions(venv))
    assert step.terminated.tolist() == [False, drops] and not step.truncated.any()
    if drops:
        assert step.final_state[1, 2 * venv.hand_obs_dim + 2] == pytest.approx(height, abs=0.01)
        assert [(i, n) for i, _, n in step.episodes] == [(1, 1)]
        # The returned observation is the next episode's: the egg is back at its start.
        assert step.state[1, 2 * venv.hand_obs_dim + 2] == pytest.approx(
            TASKS[name].object_start[2], abs=0.02
        )


def test_palm_drift_ends_catch_abreast() -> None:
    venv = DexHandsVecEnv(ABREAST, n_envs=1, seed=0)
    venv.reset()
    push_up = still_actions(venv)
    push_up[1][:, 2] = 0.3  # hand 1's forearm force, +z
    anchor = np.asarray(venv.task.palm_anchors[1])
    steps = 0
    while steps < 60:
        drift_before = np.linalg.norm(venv.datas[0].xpos[venv._palm_bodies[1]] - anchor)
        step = venv.step(push_up)
        steps += 1
        if step.terminated[0]:
            break
    assert step.terminated[0] and not step.truncated[0] and 1 < steps < 60 and drift_before < 0.1
    base_start = 2 * venv.hand_obs_dim - 26 - 6  # hand 1's base position in the state
    assert step.final_state[0, base_start + 2] > venv.task.hand_pos[1][2] + 0.02  # its base went up
    assert step.state[0, base_start + 2] == pytest.approx(venv.task.hand_pos[1][2], abs=1e-6)  # and is reset


# ----------------------------------------------------------------------------------------------- other tasks
def body_point(venv: DexHandsVecEnv, i: int, body: int, offset: np.ndarray) -> np.ndarray:
    """The point at `offset` in a body's frame, from MuJoCo's rotation matrix (not the env's quaternions)."""
    d = venv.datas[i]
    return d.xpos[body] + d.xmat[body].reshape(3, 3) @ offset


def fingertip_points(venv: DexHandsVecEnv, i: int, h: int) -> np.ndarray:
    return np.array([body_point(venv, i, tip, np.array([0.0, 0.0, 0.02])) for tip in venv._tip_bodies[h]])


def door_handles(venv: DoorVecEnv, i: int) -> list[np.ndarray]:
    face = venv.task.handle_face * 0.04
    return [
        body_point(venv, i, body, np.array([*leaf.handle_point, face]))
        for body, leaf in zip(venv._leaf_bodies, DOOR_LEAVES, strict=True)
    ]


def test_doors_and_blocks_keep_both_hands_free_and_their_objects_are_the_originals() -> None:
    for name in (*DOORS, BLOCK_STACK, PEN):
        model = build_model(TASKS[name])
        assert model.nu == 40 and model.ntendon == 8 and model.opt.timestep == pytest.approx(1.0 / 120.0)
        assert all(model.joint(f"{p}base_ball").id >= 0 for p in HAND_PREFIXES)
    blocks = build_model(TASKS[BLOCK_STACK])
    for prefix in BLOCK_PREFIXES:  # 5 cm cubes of density 100
        assert blocks.body_mass[blocks.body(f"{prefix}block").id] == pytest.approx(100.0 * 0.05**3)
    assert blocks.geom("table").size.tolist() == pytest.approx([0.25, 0.5, 0.3])


@pytest.mark.parametrize("name", DOORS)
def test_door_leaves_hinge_on_vertical_axes_and_the_handles_sit_where_the_original_reads_them(
    name: str,
) -> None:
    venv = DexHandsVecEnv(name, n_envs=1, seed=0)
    _, state = venv.reset()
    task, m, d = venv.task, venv.model, venv.datas[0]
    for leaf in DOOR_LEAVES:
        joint = m.joint(f"door/{leaf.name}_hinge")
        np.testing.assert_allclose(joint.range, [0.0, np.pi / 2])
        np.testing.assert_allclose(np.abs(d.xaxis[joint.id]), [0.0, 0.0, 1.0], atol=1e-5)
    np.testing.assert_allclose(venv.hinge_angles()[0], task.start_angle, atol=2e-3)
    # The URDF's chain by hand: its link_0 turns (x, y, z) into (-z, -x, y) of the door's root, which the
    # inward tasks turn half a turn about y; a handle is its hinge + (+-0.39, -0.5, +-0.04) in link_0.
    link0 = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    root = np.diag([-1.0, 1.0, -1.0]) if task.door_euler_zyx[1] else np.eye(3)
    right, left = venv.handles()
    if task.start_angle == 0.0:
        for leaf, handle in zip(DOOR_LEAVES, (right, left), strict=True):
            local = np.add(leaf.hinge, [*leaf.handle_point, 0.04 * task.handle_face])
            np.testing.assert_allclose(handle[0], np.add(task.door_pos, root @ link0 @ local), atol=1e-6)
            assert handle[0, 0] > 0.0  # on the face towards the hands (+x)
    else:  # open: the leaves stand at right angles to the doorway, towards the hands on the inward tasks
        assert np.sign(right[0, 0]) == np.sign(left[0, 0]) == (1.0 if task.door_euler_zyx[1] else -1.0)
        assert abs(right[0, 1] - left[0, 1]) > 0.5
    # Tail: door pose, its (zero) velocities, then the left handle and the right handle.
    tail = state[0, 2 * venv.hand_obs_dim :]
    np.testing.assert_allclose(tail[:3], task.door_pos, atol=1e-6)
    np.testing.assert_allclose(tail[7:13], 0.0, atol=1e-9)
    np.testing.assert_allclose(tail[13:], np.r_[left[0], right[0]], atol=1e-6)
    # The hand block's base position is the palm centre the original observes, not the mount.
    centre = body_point(venv, 0, venv._palm_bodies[0], np.array([0.0, -0.02, 0.08]))
    np.testing.assert_allclose(state[0, venv.hand_obs_dim - 32 : venv.hand_obs_dim - 29], centre, atol=1e-6)


def test_door_reward_and_success_on_hand_computed_states() -> None:
    right, left = np.array([[0.0, 0.3, 0.7]]), np.array([[0.0, -0.3, 0.7]])
    near = [np.tile(right + [0.05, 0.0, 0.0], (1, 5, 1)), np.tile(left + [0.0, 0.0, 0.05], (1, 5, 1))]
    reward, succeeded, rd, ld = door_reward(right, left, *near, opens=True, reward_offset=2.0)
    assert (rd[0], ld[0]) == pytest.approx((0.25, 0.25))
    assert reward[0] == pytest.approx(2.0 - 0.5 + 2 * 0.6) and succeeded[0]  # gap 0.6 > 0.5
    reward, succeeded, _, _ = door_reward(right, left, *near, opens=False, reward_offset=6.0)
    assert reward[0] == pytest.approx(6.0 - 0.5 + (1 - 2 * 0.6)) and not succeeded[0]
    # Fingertips 0.2 m away each (1.0 in sum): no progress term.
    far = [np.tile(right + [0.2, 0.0, 0.0], (1, 5, 1)), near[1]]
    reward, _, rd, _ = door_reward(right, left, *far, opens=True, reward_offset=2.0)
    assert rd[0] == pytest.approx(1.0) and reward[0] == pytest.approx(2.0 - 1.25)
    closed = np.array([[0.0, 0.03, 0.7]]), np.array([[0.0, -0.03, 0.7]])
    _, succeeded, _, _ = door_reward(*closed, *near, opens=False, reward_offset=2.0)
    assert succeeded[0]


@pytest.mark.parametrize("name", [OPEN_INWARD, CLOSE_OUTWARD])
def test_door_step_reward_follows_the_formula_and_far_fingers_end_the_episode(name: str) -> None:
    venv = DexHandsVecEnv(name, n_envs=2, seed=0)
    venv.reset()
    # Copy 1: hand 0 slid 1 m back along x, its fingertips far beyond the reset distance from its handle.
    d = venv.datas[1]
    d.qpos[venv.model.joint("rh/base_slide_x").qposadr[0]] = 1.0
    mujoco.mj_forward(venv.model, d)
    step = venv.step(still_actions(venv))
    right, left = door_handles(venv, 0)
    tips = [fingertip_points(venv, 0, h) for h in range(2)]
    dists = [np.linalg.norm(tips[0] - right, axis=1).sum(), np.linalg.norm(tips[1] - left, axis=1).sum()]
    gap = abs(right[1] - left[1])
    near = max(dists) < 0.5
    progress = (2 * gap if venv.task.opens else 1 - 2 * gap) if near else 0.0
    assert step.reward[0] == pytest.approx(venv.task.reward_offset - sum(dists) + progress, rel=1e-5)
    assert step.terminated.tolist() == [False, True] and not step.truncated.any()
    assert venv.successes[0] == (gap > 0.5 if venv.task.opens else gap < 0.5)


def test_block_stack_reward_and_success_on_hand_computed_states() -> None:
    target = np.array([0.0, 0.1, 0.625])  # block 1's start
    base, top = np.array([[0.0, 0.0, 0.625]]), np.array([[0.0, 0.0, 0.675]])
    tips = [np.tile(base + [0.0, 0.05, 0.0], (1, 5, 1)), np.tile(top + [0.0, -0.05, 0.0], (1, 5, 1))]
    reward, stack, rd, ld = block_stack_reward(base, top, *tips, target)
    assert (rd[0], ld[0], stack[0]) == pytest.approx((0.25, 0.25, 2.5))
    assert reward[0] == pytest.approx(1.5 - 0.5 + 2 * 0.24 + 2.5)
    # Block 2 hovering 2 cm and 4 cm above its place: stacked enough (> 1), then not.
    for height, expected in ((0.02, 1.5), (0.04, 0.5)):
        _, stack, _, _ = block_stack_reward(base, top + [0.0, 0.0, height], *tips, target)
        assert stack[0] == pytest.approx(expected)
    # Block 1 8 cm from its place (x): no stack term; its hand's tips are now hypot(8, 5) cm from it.
    reward, stack, rd, _ = block_stack_reward(base + [0.08, 0.0, 0.0], top, *tips, target)
    assert stack[0] == 0.0 and rd[0] == pytest.approx(5 * np.hypot(0.08, 0.05))
    assert reward[0] == pytest.approx(1.5 - rd[0] - 0.25 + 2 * (0.24 - 0.08))


def test_block_stack_step_reward_follows_the_formula_and_far_fingers_end_the_episode() -> None:
    venv = DexHandsVecEnv(BLOCK_STACK, n_envs=2, seed=0)
    _, state = venv.reset()
    tail = state[0, 2 * venv.hand_obs_dim :]
    np.testing.assert_allclose(
        tail[[0, 1, 2, 13, 14, 15]], np.r_[TASKS[BLOCK_STACK].block_starts].ravel(), atol=1e-6
    )
    d = venv.datas[1]
    d.qpos[venv.model.joint("lh/base_slide_z").qposadr[0]] = 0.3  # hand 1 lifted 30 cm off its block
    mujoco.mj_forward(venv.model, d)
    step = venv.step(still_actions(venv))
    blocks = [venv.datas[0].xpos[b] for b in venv._block_bodies]
    dists = [np.linalg.norm(fingertip_points(venv, 0, h) - blocks[h], axis=1).sum() for h in range(2)]
    base_dist = np.linalg.norm(blocks[0] - [0.0, 0.0, 0.625])
    top_dist = np.linalg.norm(blocks[1] - [0.0, 0.0, 0.675])
    lift = 2 * (0.24 - top_dist - base_dist) if max(dists) < 0.5 else 0.0
    assert step.reward[0] == pytest.approx(
        1.5 - sum(dists) + lift, rel=1e-5
    )  # blocks far apart: no stack term
    assert step.terminated.tolist() == [False, True] and not venv.successes.any()


def test_over2underarm_egg_starts_on_the_upright_hand_and_a_drifting_base_ends_the_episode() -> None:
    venv = DexHandsVecEnv(OVER2UNDERARM, n_envs=1, seed=0)
    venv.reset()
    d, m = venv.datas[0], venv.model
    touching = {m.geom(c.geom1).name + m.geom(c.geom2).name for c in d.contact[: d.ncon]}
    assert any("egg/" in t and "rh/" in t for t in touching)  # held by hand 0's fingertips
    push_up = still_actions(venv)
    push_up[1][:, 2] = 1.0  # hand 1's forearm force, +z: its base leaves (0, -0.8, 0.5)
    steps = 0
    while steps < 40:
        step = venv.step(push_up)
        steps += 1
        if step.terminated[0]:
            break
    assert step.terminated[0] and 1 < steps < 40
    base = 2 * venv.hand_obs_dim - 26 - 6  # hand 1's base position in the state: its mount, as in Catch*
    assert step.final_state[0, base + 2] > 0.5 + 0.09 and step.state[0, base + 2] == pytest.approx(
        0.5, abs=1e-6
    )


def test_pen_lies_along_the_hands_its_cap_slides_off_its_axis_and_the_handle_points_are_the_originals() -> (
    None
):
    venv = DexHandsVecEnv(PEN, n_envs=1, seed=0)
    _, state = venv.reset()
    m, d = venv.model, venv.datas[0]
    slide = m.joint("pen/cap_slide")
    np.testing.assert_allclose(slide.range, [0.0, 0.492])  # the URDF's limit (not scaled with the meshes)
    # The URDF's chain turns the pen's axis (its body's -y, the way the cap comes off) to world +y: the cap
    # towards hand 0 at y = +0.2, the pen's body towards hand 1.
    np.testing.assert_allclose(d.xaxis[slide.id], [0.0, 1.0, 0.0], atol=2e-3)
    cap, body = venv.handles()
    np.testing.assert_allclose(cap[0], [0.0, 0.1, 0.6], atol=2e-3)  # pen start + 0.1 along the axis
    np.testing.assert_allclose(body[0], [0.0, -0.07, 0.6], atol=2e-3)
    np.testing.assert_allclose(state[0, -6:], np.r_[cap[0], body[0]], atol=1e-6)  # tail: cap, then body
    # 500 kg/m^3 over about 0.36 m of a 1 cm radius barrel and a 13 cm cap.
    assert 0.05 < m.body_mass[venv._pen_body] < 0.07 and 0.03 < m.body_mass[venv._pen_cap] < 0.045


def test_pen_reward_and_success_on_hand_computed_states() -> None:
    cap, body = np.array([[0.0, 0.1, 0.61]]), np.array([[0.0, -0.07, 0.61]])
    tips = [np.tile(cap + [0.0, 0.0, 0.04], (1, 5, 1)), np.tile(body + [0.0, 0.0, 0.05], (1, 5, 1))]
    reward, succeeded, rd, ld = pen_reward(cap, body, *tips)
    assert (rd[0], ld[0]) == pytest.approx((0.2, 0.25))
    assert reward[0] == pytest.approx(np.exp(-2.0) + np.exp(-2.5) + 5 * 0.17 - 0.8) and not succeeded[0]
    pulled = cap + [0.0, 0.15, 0.0]  # 0.32 m from the body point: the cap is off, hand 0's tips with it
    with_cap = [np.tile(pulled + [0.0, 0.0, 0.04], (1, 5, 1)), tips[1]]
    reward, succeeded, _, _ = pen_reward(pulled, body, *with_cap)
    assert succeeded[0] and reward[0] == pytest.approx(np.exp(-2.0) + np.exp(-2.5) + 5 * 0.32 - 0.8)
    far = [np.tile(pulled + [0.0, 0.0, 0.16], (1, 5, 1)), tips[1]]  # 0.8 in sum: no pull term
    reward, succeeded, _, _ = pen_reward(pulled, body, *far)
    assert succeeded[0] and reward[0] == pytest.approx(np.exp(-8.0) + np.exp(-2.5))


def test_pen_step_reward_follows_the_formula_and_far_fingers_end_the_episode() -> None:
    venv = DexHandsVecEnv(PEN, n_envs=2, seed=0)
    venv.reset()
    d = venv.datas[1]
    d.qpos[venv.model.joint("lh/base_slide_z").qposadr[0]] = 0.3  # hand 1 lifted 30 cm more
    mujoco.mj_forward(venv.model, d)
    step = venv.step(still_actions(venv))
    cap = body_point(venv, 0, venv._pen_cap, np.array([0.0, -0.1, 0.0]))
    body = body_point(venv, 0, venv._pen_body, np.array([0.0, 0.07, 0.0]))
    rd = np.linalg.norm(fingertip_points(venv, 0, 0) - cap, axis=1).sum()
    ld = np.linalg.norm(fingertip_points(venv, 0, 1) - body, axis=1).sum()
    pull = 5 * np.linalg.norm(cap - body) - 0.8 if max(rd, ld) < 0.75 else 0.0
    assert step.reward[0] == pytest.approx(np.exp(-10 * rd) + np.exp(-10 * ld) + pull, rel=1e-5, abs=1e-9)
    assert step.terminated.tolist() == [False, True] and not venv.successes.any()


# ----------------------------------------------------------------------------------------------- determinism
@pytest.mark.parametrize("name", [OVER, ABREAST])
def test_same_seed_same_trajectory_and_state_round_trip(name: str) -> None:
    def actions(rng: np.random.Generator, venv: DexHandsVecEnv) -> list[np.ndarray]:
        return [rng.uniform(-0.3, 0.3, (venv.n_envs, d)) for d in venv.act_dims]

    a, b, c = (DexHandsVecEnv(name, n_envs=3, seed=s) for s in (7, 7, 8))
    oa, oc = a.reset()[1], c.reset()[1]
    np.testing.assert_array_equal(oa, b.reset()[1])
    assert not np.array_equal(oa, oc)
    ra, rb = np.random.default_rng(0), np.random.default_rng(0)
    for _ in range(10):
        np.testing.assert_array_equal(a.step(actions(ra, a)).state, b.step(actions(rb, b)).state)
    saved = pickle.loads(pickle.dumps(a.get_state()))
    rng_state = ra.bit_generator.state
    first = [a.step(actions(ra, a)) for _ in range(40)]
    fresh = DexHandsVecEnv(name, n_envs=3, seed=123)
    fresh.reset()
    fresh.set_state(saved)
    ra.bit_generator.state = rng_state
    second = [fresh.step(actions(ra, fresh)) for _ in range(40)]
    assert sum(len(s.episodes) for s in first) > 0 or name == OVER
    for x, y in zip(first, second, strict=True):
        for field in ("state", "reward", "terminated", "truncated", "final_state"):
            np.testing.assert_array_equal(getattr(x, field), getattr(y, field))
        np.testing.assert_array_equal(x.obs[1], y.obs[1])
        assert x.episodes == y.episodes


# ----------------------------------------------------------------------------------------------- bad input
def test_bad_arguments_and_actions_fail_with_one_line_errors() -> None:
    with pytest.raises(ValueError, match="obs_mode must be one of local, global, got 'full'"):
        DexHandsVecEnv(OVER, obs_mode="full")
    with pytest.raises(ValueError, match="n_envs must be an integer >= 1, got 0"):
        DexHandsVecEnv(OVER, n_envs=0)
    venv = DexHandsVecEnv(OVER, n_envs=2)
    with pytest.raises(RuntimeError, match="call reset"):
        venv.step(still_actions(venv))
    venv.reset()
    with pytest.raises(ValueError, match=r"action shapes \(2, 20\), \(2, 19\) do not match"):
        venv.step([np.zeros((2, 20)), np.zeros((2, 19))])
    with pytest.raises(ValueError, match="expected actions for 2 agents, got 1"):
        venv.step([np.zeros((2, 20))])
    bad = still_actions(venv)
    bad[0][1, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        venv.step(bad)
    other = DexHandsVecEnv(UNDERARM, n_envs=2)
    other.reset()
    with pytest.raises(ValueError, match="scenario='MuJoCo-ShadowHandCatchUnderarm'"):
        venv.set_state(other.get_state())
    with pytest.raises(ValueError, match="not a vector env state"):
        venv.set_state({"physics": []})


# ----------------------------------------------------------------------------------------------- sweep
@pytest.mark.slow  # composes all 250 cells' configs
def test_main_sweep_is_the_ten_ports_by_five_algorithms_by_five_seeds_with_tables_3_and_4() -> None:
    from harness.sweep import expand, load_sweep

    cells = expand(load_sweep("sweeps/dexhands_main.yaml"))
    assert sorted({(c.env, c.algo, c.seed) for c in cells}) == sorted(
        (env, algo, seed)
        for env in MUJOCO_DEXHANDS_SCENARIOS
        for algo in ("happo", "mappo", "hatrpo", "a2po", "madpo")
        for seed in range(1, 6)
    )
    for cell in cells:
        cfg = cell.config
        assert (cfg.train.n_envs, cfg.train.rollout_steps, cfg.train.ppo_epochs) == (128, 75, 5)  # Table 3
        assert (list(cfg.train.hidden), cfg.train.clip, cfg.train.actor_lr) == ([256, 256, 256], 0.2, 5e-4)
        assert (cfg.train.gamma, cfg.train.final_gain) == (0.99, 0.01)  # Table 3 (the networks are ReLU)
        if cfg.algo.name == "madpo":
            assert (cfg.algo.lam, cfg.algo.sigma) == TABLE_4[cfg.env.name]


# ----------------------------------------------------------------------------------------------- training
@pytest.mark.slow  # one short run per algorithm with [256, 256, 256] networks
@pytest.mark.parametrize("algo", ["happo", "mappo", "hatrpo", "a2po", "madpo"])
def test_every_algorithm_trains_on_a_port(algo: str, tmp_path: Path) -> None:
    from madpo.sink import TOPIC_EPISODE, TOPIC_ITERATION, MemorySink
    from madpo.train import train_run

    overrides = [f"algo={algo}", f"env={OVER}", "budget=smoke", "train.n_envs=2", "train.rollout_steps=40"]
    overrides += ["budget.total_steps=160"]  # 2 iterations; the first episode ends at step 75
    if algo == "madpo":
        overrides.append("algo.divergence_samples=40")
    sink = MemorySink()
    train_run(compose_config(overrides), tmp_path, sink)
    iterations = sink.records[TOPIC_ITERATION]
    assert [r["iteration"] for r in iterations] == [0, 1] and iterations[-1]["env_steps"] == 160
    assert all(np.isfinite(r["loss/value"]) for r in iterations)
    episodes = sink.records[TOPIC_EPISODE]
    assert [e["length"] for e in episodes] == [75, 75]
    assert all(0.0 < e["return"] < 75.0 for e in episodes)


@pytest.mark.parametrize(
    ("shape_a", "shape_b"), [((3,), (3,)), ((20, 3), (20, 3)), ((20, 5, 3), (3,)), ((7, 1, 3), (1, 4, 3))]
)
def test_cross3_is_np_cross_bit_for_bit(shape_a: tuple[int, ...], shape_b: tuple[int, ...]) -> None:
    rng = np.random.default_rng(sum(shape_a) + 10 * sum(shape_b))
    for scale in (1e-8, 1.0, 1e6):
        a, b = rng.normal(size=shape_a) * scale, rng.normal(size=shape_b)
        assert np.array_equal(formulas.cross3(a, b), np.cross(a, b))
    q = rng.normal(size=(20, 4))
    v = rng.normal(size=(20, 3))
    vec, w = q[:, :3], q[:, 3:]
    t = 2.0 * np.cross(vec, v)
    assert np.array_equal(formulas.quat_apply(q, v), v + w * t + np.cross(vec, t))
