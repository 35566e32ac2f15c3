"""The vector env equals gymnasium-robotics' MaMuJoCo parallel_env exactly, in every scenario and obs mode.

Each vector-env copy i is compared with its own parallel_env reset with `copy_seeds[i]` (same reset noise),
stepped with the same actions and reset whenever it finishes, as the vector env auto-resets. With
action_map=clip the reference gets the actions clipped to the actuator ranges; with affine it gets them
mapped from [-1, 1] onto the ranges and not clipped (HARL's NormalizedActions), so out-of-range actions
are charged their control cost by gymnasium itself while MuJoCo clamps what the physics sees.
Observations, state and reward are compared after the cast to float32 the vector env returns, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from madpo.envs import make_vec_env
from madpo.envs.catalog import MAMUJOCO_SCENARIOS
from madpo.envs.scenarios import reference_env

N_ENVS = 2
STEPS = 300
# Short time limits, so every run crosses time limits as well as falls (Humanoid falls within ~15-40 steps).
TIME_LIMIT = {"Humanoid-17x1": 24}  # default 50
CAN_FALL = ("Ant", "Walker2d", "Humanoid")
ACTION_SCALE = np.array([[1.0], [0.02]])


def f32(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float32)


def assert_same(actual, expected, what: str) -> None:
    assert np.array_equal(f32(actual), f32(expected)), f"{what}: differs from gymnasium-robotics"


@pytest.mark.parametrize("action_map", ["clip", "affine"])
@pytest.mark.parametrize("name", MAMUJOCO_SCENARIOS)
def test_vector_env_equals_mamujoco(name: str, action_map: str) -> None:
    time_limit = TIME_LIMIT.get(name, 50)
    venvs = {
        mode: make_vec_env(name, N_ENVS, mode, seed=5, max_episode_steps=time_limit, action_map=action_map)
        for mode in ("global", "local")
    }
    glob, local = venvs["global"], venvs["local"]
    assert glob.copy_seeds == local.copy_seeds
    refs = [reference_env(name, agent_obsk=1, max_episode_steps=time_limit) for _ in range(N_ENVS)]
    agents = refs[0].possible_agents
    ctrlrange = glob.model.actuator_ctrlrange
    one_hot = np.eye(glob.n_agents, dtype=np.float32)

    def compare_obs(g_obs, l_obs, state, i: int, ref_obs: dict, ref, what: str) -> None:
        assert_same(state[i], ref.state(), f"{what} state, copy {i}")
        for k, agent in enumerate(agents):
            assert_same(l_obs[k][i], ref_obs[agent], f"{what} local obs of {agent}, copy {i}")
            assert_same(
                g_obs[k][i], np.concatenate([f32(ref.state()), one_hot[k]]), f"{what} global obs {agent}"
            )

    (g_obs, g_state), (l_obs, l_state) = glob.reset(), local.reset()
    assert np.array_equal(g_state, l_state)
    for i, ref in enumerate(refs):
        ref_obs, _ = ref.reset(seed=glob.copy_seeds[i])
        compare_obs(g_obs, l_obs, g_state, i, ref_obs, ref, "reset")

    rng = np.random.default_rng(0)
    terminations = truncations = 0
    for t in range(STEPS):
        # Copy 0 acts up to twice the bounds (clipping is exercised, robots that can fall do); copy 1 acts
        # gently, so that robots that can fall also reach the time limit.
        actions = [(rng.uniform(-2, 2, (N_ENVS, d)) * ACTION_SCALE).astype(np.float32) for d in glob.act_dims]
        g, lo = glob.step(actions), local.step(actions)
        assert np.array_equal(g.reward, lo.reward) and np.array_equal(g.state, lo.state)
        for i, ref in enumerate(refs):
            ref_actions = {}
            for k, agent in enumerate(agents):
                low, high = ctrlrange[glob.agent_act_ids[k]].T
                action = actions[k][i].astype(np.float64)
                if action_map == "clip":
                    ref_actions[agent] = np.clip(action, low, high)
                else:
                    ref_actions[agent] = (high + low) / 2.0 + (high - low) / 2.0 * action
            ref_obs, reward, terminated, truncated, _ = ref.step(ref_actions)
            a0 = agents[0]
            assert_same(g.reward[i], reward[a0], f"step {t} reward, copy {i}")
            assert (g.terminated[i], g.truncated[i]) == (terminated[a0], truncated[a0]), (
                f"step {t} done flags"
            )
            compare_obs(g.final_obs, lo.final_obs, g.final_state, i, ref_obs, ref, f"step {t} final")
            if terminated[a0] or truncated[a0]:
                terminations += bool(terminated[a0])
                truncations += bool(truncated[a0])
                ref_obs, _ = ref.reset()
            compare_obs(g.obs, lo.obs, g.state, i, ref_obs, ref, f"step {t}")
    assert truncations >= 1, f"{name}: no episode reached the time limit"
    if name.split("-")[0] in CAN_FALL:
        assert terminations >= 1, f"{name}: no episode terminated, the health rules went untested"
