"""HARL's Multi-Agent MuJoCo env interface, served by gymnasium-robotics' MaMuJoCo (mamujoco_v1).

Used by scripts/harl_reference.sh to run PKU-MARL/HARL's own HAPPO with nothing swapped but the
environment. HARL's MaMuJoCo wrapper needs mujoco-py and gym 0.21, which do not install here; this module
offers the same interface, with what an agent sees and how its actions reach the robot kept as HARL has
them (read from HARL d539bad, harl/envs/mamujoco/multiagent_mujoco/mujoco_multi.py):

* obs of agent i: the robot's full single-agent observation with a one-hot agent id appended, then that
  vector standardised by its own mean and std (per row); share_obs: the full observation, standardised
  the same way, identical for every agent (HARL's "EP" state). Spaces: Box(-10, 10) of those lengths.
* actions: agent actions are concatenated in agent order into the robot's action vector (agent i drives
  the i-th block of actuators, in the model's actuator order), mapped affinely from [-1, 1] to the
  actuator range (the identity for HalfCheetah and Walker2d), and not clipped (MuJoCo clamps the
  controls; the control cost sees the raw action, as with HARL's gym envs).
* reward: the team reward, as [[r]] per agent; done: terminated or time limit, for every agent; when
  done, info["bad_transition"] is True iff the step count reached episode_limit (HARL's rule);
  available actions: None.
* seeding: seed(s) is applied at the next reset, and later resets continue that RNG (gym 0.21's way).

MaMuJoCo (mamujoco_v1.parallel_env) builds the robot (gymnasium's {robot}-v5 with a TimeLimit of
episode_limit), the agent factorization (from its joint graph) and the global state (its state()); a step
maps the agent actions through its local->global action map and steps its single-agent env.

Differences that cannot be removed: the robots are gymnasium's v5 MuJoCo models (mujoco bindings), not
gym's v2 (mujoco-py). For Walker2d, v5 gives both feet friction 1.9 (v2: left 1.9, right 0.9) and no
healthy reward on the step that terminates; HalfCheetah-v5 matches v2 in model, reward and reset noise.

`install()` puts an import hook in place so that HARL's own `from harl.envs.mamujoco.multiagent_mujoco
.mujoco_multi import MujocoMulti` (in harl/utils/envs_tools.py) gets the class below; the reference venv
runs it from a .pth file, so HARL's examples/train.py is used unchanged, in every worker process.

`python harl_mamujoco_adapter.py --check [SCENARIO AGENT_CONF]` prints the spaces and checks a few steps.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import os
import re
import sys

HARL_PACKAGE = "harl.envs.mamujoco.multiagent_mujoco"
HARL_MODULE = HARL_PACKAGE + ".mujoco_multi"


def robot_name(scenario: str) -> str:
    """HARL's scenario name ('HalfCheetah-v2') -> gymnasium-robotics' ('HalfCheetah')."""
    return re.sub(r"-v\d+$", "", scenario)


class MujocoMulti:
    """HARL's MaMuJoCo env interface (constructor, spaces, step/reset/seed) over mamujoco_v1."""

    def __init__(self, env_args: dict, **_ignored):
        import gymnasium
        import numpy as np
        from gymnasium.spaces import Box
        from gymnasium_robotics import mamujoco_v1
        from gymnasium_robotics.envs.multiagent_mujoco.obsk import get_parts_and_edges

        self._np = np
        self.scenario = env_args["scenario"]
        self.agent_conf = env_args["agent_conf"]
        self.episode_limit = int(env_args["episode_limit"])
        robot = robot_name(self.scenario)

        n_agents, per_agent = (int(x) for x in re.fullmatch(r"(\d+)x(\d+)\w*", self.agent_conf).groups())
        gym_env = gymnasium.make(f"{robot}-v5", max_episode_steps=self.episode_limit)
        n_act = gym_env.action_space.shape[0]
        if n_agents * per_agent != n_act:
            raise ValueError(
                f"{self.scenario} {self.agent_conf}: {n_agents * per_agent} != {n_act} actuators"
            )
        # Agent i owns actuators [i*per_agent, (i+1)*per_agent): HARL feeds the concatenated agent actions
        # to the robot as they are. The nodes come from the library's own joint graph (whole body).
        (whole_body,), edges, global_nodes = get_parts_and_edges(robot, None)
        by_actuator = sorted(whole_body, key=lambda node: node.act_ids)
        partition = [tuple(by_actuator[i * per_agent : (i + 1) * per_agent]) for i in range(n_agents)]
        self.ma_env = mamujoco_v1.parallel_env(
            robot,
            self.agent_conf,
            agent_obsk=env_args.get("agent_obsk", 0),
            agent_factorization={"partition": partition, "edges": edges, "globals": global_nodes},
            gym_env=gym_env,
        )
        self.agents = list(self.ma_env.possible_agents)
        self.n_agents = self.n = len(self.agents)
        self._dims = [len(part) for part in partition]
        self._low = gym_env.action_space.low.astype(np.float64)
        self._high = gym_env.action_space.high.astype(np.float64)
        self._pending_seed = None
        self.steps = 0
        self.ma_env.reset()  # HARL's wrapper resets once at construction, before it is seeded

        self.obs_size = self.ma_env.state().shape[0] + self.n_agents
        self.share_obs_size = self.ma_env.state().shape[0]
        self.observation_space = [Box(low=-10, high=10, shape=(self.obs_size,)) for _ in range(self.n_agents)]
        self.share_observation_space = [
            Box(low=-10, high=10, shape=(self.share_obs_size,)) for _ in range(self.n_agents)
        ]
        starts = np.cumsum([0, *self._dims])
        self.action_space = tuple(
            Box(gym_env.action_space.low[a:b], gym_env.action_space.high[a:b])
            for a, b in zip(starts[:-1], starts[1:], strict=True)
        )

    # --- what the agents see -------------------------------------------------------------------------
    @staticmethod
    def _standardise(np, x):
        return (x - np.mean(x)) / np.std(x)

    def get_state(self):
        np = self._np
        state = self._standardise(np, self.ma_env.state())
        return [state for _ in range(self.n_agents)]

    def get_obs(self):
        np = self._np
        state = self.ma_env.state()
        obs = []
        for i in range(self.n_agents):
            one_hot = np.zeros(self.n_agents, dtype=np.float32)
            one_hot[i] = 1.0
            obs.append(self._standardise(np, np.concatenate([state, one_hot])))
        return obs

    def get_avail_actions(self):
        return None

    # --- env loop -----------------------------------------------------------------------------------
    def step(self, actions):
        np = self._np
        acts = list(actions)
        flat = np.concatenate(
            [np.asarray(a, dtype=np.float64)[:d] for a, d in zip(acts, self._dims, strict=True)]
        )
        flat = self._low + (flat + 1.0) / 2.0 * (self._high - self._low)
        # The library's own local->global map (a round trip here, since agent i owns the i-th block), then
        # the robot's step; MaMuJoCo.step would also build per-agent local observations, which HARL's
        # agents never see, so the step goes to its single_agent_env directly (same reward, same flags).
        ma = self.ma_env
        global_action = ma.map_local_actions_to_global_action(ma.map_global_action_to_local_actions(flat))
        _, reward, terminated, truncated, info = ma.single_agent_env.step(global_action)
        self.steps += 1
        reward = float(reward)
        done = bool(terminated or truncated)
        info = dict(info)
        if done:
            info["bad_transition"] = self.steps >= self.episode_limit
        return (
            self.get_obs(),
            self.get_state(),
            [[reward]] * self.n_agents,
            [done] * self.n_agents,
            [info for _ in range(self.n_agents)],
            self.get_avail_actions(),
        )

    def reset(self, **_ignored):
        self.steps = 0
        seed, self._pending_seed = self._pending_seed, None
        self.ma_env.reset(seed=seed)
        return self.get_obs(), self.get_state(), self.get_avail_actions()

    def seed(self, seed):
        self._pending_seed = int(seed)

    def render(self, **_ignored):
        return self.ma_env.render()

    def close(self):
        self.ma_env.close()

    def get_env_info(self):
        return {
            "state_shape": self.share_obs_size,
            "obs_shape": self.obs_size,
            "n_actions": max(self._dims),
            "n_agents": self.n_agents,
            "episode_limit": self.episode_limit,
            "action_spaces": self.action_space,
        }


# --- import hook: HARL's mamujoco modules -> this class ------------------------------------------------
class _Loader(importlib.abc.Loader):
    def create_module(self, spec):
        return None

    def exec_module(self, module):
        module.MujocoMulti = MujocoMulti
        module.ADAPTER = __name__


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path, target=None):
        if fullname == HARL_PACKAGE:
            return importlib.util.spec_from_loader(fullname, _Loader(), is_package=True)
        if fullname == HARL_MODULE:
            return importlib.util.spec_from_loader(fullname, _Loader())
        return None


def install() -> None:
    """Serve HARL's MaMuJoCo modules from this file (idempotent; HARL_ADAPTER_OFF=1 turns it off)."""
    if os.environ.get("HARL_ADAPTER_OFF") == "1":
        return
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.insert(0, _Finder())


def _check(scenario: str, agent_conf: str) -> None:
    import numpy as np

    env = MujocoMulti(
        env_args={"scenario": scenario, "agent_conf": agent_conf, "agent_obsk": 0, "episode_limit": 1000}
    )
    env.seed(1)
    obs, state, avail = env.reset()
    print(
        f"{scenario} {agent_conf}: n_agents={env.n_agents} obs={env.observation_space[0].shape} "
        f"share_obs={env.share_observation_space[0].shape} act={[s.shape[0] for s in env.action_space]}"
    )
    for row in [*obs, state[0]]:
        assert abs(np.mean(row)) < 1e-9 and abs(np.std(row) - 1) < 1e-9, "rows must be standardised"
    rng = np.random.default_rng(0)
    total, steps, done = 0.0, 0, False
    while not done:
        acts = [rng.uniform(-1, 1, size=s.shape) for s in env.action_space]
        obs, state, rew, dones, infos, _ = env.step(acts)
        total, steps, done = total + rew[0][0], steps + 1, dones[0]
    print(f"  random episode: {steps} steps, return {total:.1f}, bad_transition={infos[0]['bad_transition']}")


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "--check":
        pairs = (
            [tuple(sys.argv[2:4])]
            if len(sys.argv) >= 4
            else [("HalfCheetah-v2", "6x1"), ("Walker2d-v2", "6x1")]
        )
        for sc, conf in pairs:
            _check(sc, conf)
    else:
        print(__doc__)
