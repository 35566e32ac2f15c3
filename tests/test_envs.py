"""The scenario layer: dims, partitions, orders, time limits, seeding, checkpoints, errors, `madpo envs`."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from typer.testing import CliRunner

from harness.cli import app
from madpo.envs import ScenarioError, make_vec_env
from madpo.envs.catalog import ISAAC_DEXHANDS_SCENARIOS, MAMUJOCO_SCENARIOS
from madpo.envs.scenarios import reference_env

# (agents, action dim each, global state dim) of the paper's Table 2 scenarios.
EXPECTED_SHAPES = {
    "Ant-2x4": (2, 4, 105),
    "Ant-4x2": (4, 2, 105),
    "Ant-8x1": (8, 1, 105),
    "HalfCheetah-2x3": (2, 3, 17),
    "HalfCheetah-3x2": (3, 2, 17),
    "HalfCheetah-6x1": (6, 1, 17),
    "Walker2d-2x3": (2, 3, 17),
    "Walker2d-3x2": (3, 2, 17),
    "Walker2d-6x1": (6, 1, 17),
    "Humanoid-17x1": (17, 1, 348),
}


def random_actions(venv, rng: np.random.Generator, scale: float = 1.0) -> list[np.ndarray]:
    return [rng.uniform(-scale, scale, (venv.n_envs, d)).astype(np.float32) for d in venv.act_dims]


def test_every_paper_scenario_is_covered() -> None:
    assert set(EXPECTED_SHAPES) == set(MAMUJOCO_SCENARIOS)


@pytest.mark.parametrize("name", MAMUJOCO_SCENARIOS)
def test_dims_in_both_modes(name: str) -> None:
    n_agents, act_dim, state_dim = EXPECTED_SHAPES[name]
    reference = reference_env(name, agent_obsk=1)
    local_dims = [reference.observation_space(a).shape[0] for a in reference.possible_agents]
    reference.close()
    for mode, obs_dims in (("global", [state_dim + n_agents] * n_agents), ("local", local_dims)):
        venv = make_vec_env(name, n_envs=3, obs_mode=mode)
        assert (venv.n_agents, venv.act_dims, venv.state_dim, venv.obs_dims) == (
            n_agents,
            [act_dim] * n_agents,
            state_dim,
            obs_dims,
        )
        obs, state = venv.reset()
        assert state.shape == (3, state_dim) and state.dtype == np.float32
        assert [o.shape for o in obs] == [(3, d) for d in obs_dims]
        step = venv.step(random_actions(venv, np.random.default_rng(0)))
        assert [o.shape for o in step.obs] == [(3, d) for d in obs_dims]
        assert step.reward.shape == (3,) and step.reward.dtype == np.float32
        assert step.terminated.dtype == bool and step.truncated.dtype == bool
        assert [len(lo) for lo in venv.act_low] == venv.act_dims == [len(hi) for hi in venv.act_high]
        assert [space.shape for space in venv.action_spaces] == [(d,) for d in venv.act_dims]


def test_global_obs_is_state_plus_agent_id() -> None:
    venv = make_vec_env("Ant-4x2", n_envs=2)
    obs, state = venv.reset()
    for k, agent_obs in enumerate(obs):
        assert np.array_equal(agent_obs[:, :105], state)
        assert np.array_equal(agent_obs[:, 105:], np.tile(np.eye(4, dtype=np.float32)[k], (2, 1)))


@pytest.mark.parametrize("name", MAMUJOCO_SCENARIOS)
def test_partition_covers_every_actuator_once(name: str) -> None:
    venv = make_vec_env(name, n_envs=1)
    act_ids = sorted(a for ids in venv.agent_act_ids for a in ids)
    assert act_ids == list(range(venv.model.nu))
    joints = [j for names in venv.agent_joint_names for j in names]
    actuated = {venv.model.joint(int(venv.model.actuator_trnid[a, 0])).name for a in range(venv.model.nu)}
    assert len(joints) == len(set(joints)) and set(joints) == actuated
    assert sorted(venv.default_order) == sorted(venv.specialization_order) == list(range(venv.n_agents))


def test_actions_drive_the_joints_named_for_them() -> None:
    venv = make_vec_env("Ant-8x1", n_envs=1)
    venv.reset()
    actions = [np.zeros((1, 1), dtype=np.float32) for _ in range(8)]
    actions[venv.agent_joint_names.index(["hip_3"])][0, 0] = 0.5
    venv.step(actions)
    ctrl = venv.datas[0].ctrl
    hip_3 = next(
        a for a in range(8) if venv.model.joint(int(venv.model.actuator_trnid[a, 0])).name == "hip_3"
    )
    assert ctrl[hip_3] == 0.5 and np.count_nonzero(ctrl) == 1


def test_splits_the_library_lacks() -> None:
    assert make_vec_env("HalfCheetah-3x2", 1).agent_joint_names == [
        ["bfoot", "bshin"],
        ["bthigh", "ffoot"],
        ["fshin", "fthigh"],
    ]
    assert make_vec_env("Walker2d-3x2", 1).agent_joint_names == [
        ["foot_joint", "leg_joint"],
        ["thigh_joint", "foot_left_joint"],
        ["leg_left_joint", "thigh_left_joint"],
    ]
    walker = make_vec_env("Walker2d-6x1", 1).agent_joint_names
    assert walker == [[j] for j in ("thigh_joint", "leg_joint", "foot_joint")] + [
        [j] for j in ("thigh_left_joint", "leg_left_joint", "foot_left_joint")
    ]
    assert [j for (j,) in make_vec_env("Ant-8x1", 1).agent_joint_names] == [
        f"{part}_{leg}" for leg in range(1, 5) for part in ("hip", "ankle")
    ]
    assert len(make_vec_env("Humanoid-17x1", 1).agent_joint_names) == 17


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("Walker2d-6x1", ["thigh", "thigh_left", "leg", "leg_left", "foot", "foot_left"]),
        ("HalfCheetah-6x1", ["bthigh", "fthigh", "bshin", "fshin", "bfoot", "ffoot"]),
        ("Ant-8x1", ["hip_1", "hip_2", "hip_3", "hip_4", "ankle_1", "ankle_2", "ankle_3", "ankle_4"]),
    ],
)
def test_specialization_order_puts_same_role_joints_together(name: str, expected: list[str]) -> None:
    venv = make_vec_env(name, 1)
    ordered = [venv.agent_joint_names[a][0].removesuffix("_joint") for a in venv.specialization_order]
    assert ordered == expected


def test_specialization_order_of_humanoid_pairs_left_and_right() -> None:
    venv = make_vec_env("Humanoid-17x1", 1)
    ordered = [venv.agent_joint_names[a][0] for a in venv.specialization_order]
    for joint in ("hip_x", "hip_y", "hip_z", "knee", "shoulder1", "shoulder2", "elbow"):
        right = ordered.index(f"right_{joint}")
        assert ordered[right + 1] == f"left_{joint}"


def test_time_limit_truncates_and_bootstraps_from_the_final_state() -> None:
    limited = make_vec_env("HalfCheetah-6x1", n_envs=3, seed=2, max_episode_steps=5)
    unlimited = make_vec_env("HalfCheetah-6x1", n_envs=3, seed=2)
    limited.reset(), unlimited.reset()
    rng = np.random.default_rng(1)
    rewards = []
    for t in range(5):
        actions = random_actions(limited, rng)
        step, free = limited.step(actions), unlimited.step(actions)
        rewards.append(step.reward)
        assert not step.terminated.any()
        assert step.truncated.all() == (t == 4) and step.truncated.any() == (t == 4)
    # The final state is the one an unlimited env reaches; the returned state is a fresh episode's.
    assert np.array_equal(step.final_state, free.state)
    assert all(np.array_equal(f, u) for f, u in zip(step.final_obs, free.obs, strict=True))
    assert not np.array_equal(step.state, free.state)
    assert [(i, length) for i, _, length in step.episodes] == [(0, 5), (1, 5), (2, 5)]
    returns = np.sum(rewards, axis=0, dtype=np.float64)
    np.testing.assert_allclose([r for _, r, _ in step.episodes], returns, rtol=1e-5)
    # The next episode counts from zero again.
    for _ in range(4):
        assert not limited.step(random_actions(limited, rng)).truncated.any()


def test_falling_terminates_not_truncates() -> None:
    venv = make_vec_env("Walker2d-6x1", n_envs=4, seed=0, max_episode_steps=1000)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(200):
        step = venv.step(random_actions(venv, rng))
        if step.terminated.any():
            break
    assert step.terminated.any() and not step.truncated.any()
    for i, _, length in step.episodes:
        assert step.terminated[i] and length < 1000
        z, angle = step.final_state[i, 0], step.final_state[i, 1]  # Walker2d state: qpos[1:] first
        assert not (0.8 < z < 2.0 and -1.0 < angle < 1.0)
        z, angle = step.state[i, 0], step.state[i, 1]  # the new episode starts upright
        assert 0.8 < z < 2.0 and -1.0 < angle < 1.0


def test_same_seed_same_trajectory_other_seed_other() -> None:
    def rollout(seed: int) -> list[np.ndarray]:
        venv = make_vec_env("Ant-4x2", n_envs=3, obs_mode="local", seed=seed, max_episode_steps=30)
        obs, state = venv.reset()
        rng = np.random.default_rng(4)
        out = [state, *obs]
        for _ in range(60):
            step = venv.step(random_actions(venv, rng))
            out += [step.state, step.reward, step.terminated, step.truncated, *step.obs]
        return out

    first, again, other = rollout(11), rollout(11), rollout(12)
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    assert not np.array_equal(first[0], other[0])
    venv = make_vec_env("Ant-4x2", n_envs=3, seed=11)
    assert len(set(venv.copy_seeds)) == 3


@pytest.mark.parametrize("name", ["Ant-4x2", "Walker2d-6x1", "Humanoid-17x1"])
def test_get_state_set_state_continues_identically(name: str) -> None:
    venv = make_vec_env(name, n_envs=3, seed=3, max_episode_steps=25)
    venv.reset()
    rng = np.random.default_rng(5)
    for _ in range(10):
        venv.step(random_actions(venv, rng, scale=2.0))
    snapshot = pickle.loads(pickle.dumps(venv.get_state()))
    actions = [random_actions(venv, rng, scale=2.0) for _ in range(40)]  # crosses falls and time limits

    def continue_from(env) -> list:
        out = []
        for a in actions:
            step = env.step(a)
            out += [step.state, step.reward, step.terminated, step.truncated, step.final_state, *step.obs]
            out.append(np.array(step.episodes, dtype=np.float64).reshape(-1, 3))
        return out

    expected = continue_from(venv)
    restored = make_vec_env(name, n_envs=3, seed=99, max_episode_steps=25)
    restored.set_state(snapshot)
    assert all(np.array_equal(a, b) for a, b in zip(expected, continue_from(restored), strict=True))


def test_set_state_rejects_a_state_of_another_env() -> None:
    state = make_vec_env("Ant-4x2", n_envs=2).get_state()
    with pytest.raises(ValueError, match="n_envs"):
        make_vec_env("Ant-4x2", n_envs=3).set_state(state)
    with pytest.raises(ValueError, match="scenario"):
        make_vec_env("Ant-2x4", n_envs=2).set_state(state)
    with pytest.raises(ValueError, match="format"):
        make_vec_env("Ant-4x2", n_envs=2).set_state({"physics": []})


def test_unknown_scenario_lists_the_valid_ones() -> None:
    with pytest.raises(ScenarioError) as error:
        make_vec_env("Ant-3x3")
    message = str(error.value)
    assert "unknown scenario 'Ant-3x3'" in message and "\n" not in message
    assert all(name in message for name in MAMUJOCO_SCENARIOS)


@pytest.mark.parametrize("name", ISAAC_DEXHANDS_SCENARIOS[:2])
def test_isaac_scenario_stops_with_the_isaac_gym_message(name: str) -> None:
    with pytest.raises(ScenarioError, match="Isaac Gym") as error:
        make_vec_env(name)
    assert "HalfCheetah-6x1" in str(error.value)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_envs": 0}, "n_envs must be an integer >= 1"),
        ({"obs_mode": "full"}, "obs_mode must be one of global, local"),
        ({"agent_obsk": -1}, "agent_obsk must be an integer >= 0"),
        ({"seed": -3}, "seed must be an integer >= 0"),
        ({"max_episode_steps": 0}, "max_episode_steps must be an integer >= 1"),
        ({"n_envs": 2.5}, "n_envs must be an integer"),
    ],
)
def test_bad_arguments_say_what_is_wrong(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make_vec_env("HalfCheetah-6x1", **kwargs)


def test_bad_actions_say_what_is_wrong() -> None:
    venv = make_vec_env("HalfCheetah-2x3", n_envs=2)
    good = [np.zeros((2, 3), dtype=np.float32)] * 2
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(good)
    venv.reset()
    with pytest.raises(ValueError, match="expected actions for 2 agents, got 1"):
        venv.step(good[:1])
    with pytest.raises(ValueError, match="action shapes"):
        venv.step([np.zeros((2, 2)), np.zeros((2, 4))])
    with pytest.raises(ValueError, match="NaN"):
        venv.step([np.full((2, 3), np.nan), np.zeros((2, 3))])


def test_actions_are_clipped_to_the_bounds() -> None:
    venv = make_vec_env("Humanoid-17x1", n_envs=1)
    venv.reset()
    venv.step([np.full((1, 1), 5.0 if k % 2 else -5.0, dtype=np.float32) for k in range(17)])
    ctrl = venv.datas[0].ctrl
    assert np.array_equal(np.abs(ctrl), venv.model.actuator_ctrlrange[:, 1])
    assert all(np.array_equal(lo, -hi) for lo, hi in zip(venv.act_low, venv.act_high, strict=True))


@pytest.mark.parametrize("columns", [80, 200])
def test_envs_command_prints_every_scenario_with_no_value_cut(columns: int) -> None:
    result = CliRunner().invoke(app, ["envs"], env={"COLUMNS": str(columns)})
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert max(len(line) for line in lines) <= columns
    for name in MAMUJOCO_SCENARIOS + ISAAC_DEXHANDS_SCENARIOS:
        assert any(line.startswith(f"{name} ") for line in lines), name
    header = next(line for line in lines if line.startswith("scenario "))
    humanoid = next(line for line in lines if line.startswith("Humanoid-17x1 "))
    columns_shown = header.replace("runs here", "runs_here").split()
    assert {"scenario", "agents", "act", "obs", "local", "runs_here"} <= set(columns_shown)
    values = {"scenario": "Humanoid-17x1", "agents": "17", "act": "1", "obs": "365", "local": "38-92"}
    values |= {"state": "348", "suite": "mamujoco", "runs_here": "yes"}
    assert humanoid.split() == [values[c] for c in columns_shown]
    isaac = next(line for line in lines if line.startswith(f"{ISAAC_DEXHANDS_SCENARIOS[0]} "))
    assert isaac.endswith("no: needs Isaac Gym")


def test_envs_command_rejects_a_negative_depth() -> None:
    result = CliRunner().invoke(app, ["envs", "--agent-obsk", "-1"])
    assert result.exit_code == 2 and "--agent-obsk must be >= 0" in result.output


def test_the_shipped_dims_table_is_what_the_scenarios_build() -> None:
    """`madpo envs` reads madpo/envs/scenario_dims.json; it must equal a live build of every scenario
    (remake it with `python -m madpo.envs.info --write` when this fails)."""
    from madpo.envs.info import all_scenarios, scenario_info, scenario_table

    table = scenario_table()
    assert [info.name for info in table] == list(all_scenarios())
    assert table == [scenario_info(name) for name in all_scenarios()]
    # another depth is built, not read
    deeper = {info.name: info for info in scenario_table(agent_obsk=2)}
    assert deeper["Humanoid-17x1"] == scenario_info("Humanoid-17x1", 2) != scenario_info("Humanoid-17x1", 1)
