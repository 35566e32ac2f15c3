"""N copies of a Multi-Agent MuJoCo scenario stepped in one process, with batched numpy observations.

One MjModel, one MjData per copy, `mj_step(model, data, nstep=frame_skip)` per copy; everything else
(action mapping, observations in both modes, reward, termination, time limit, auto-reset) is batched numpy
over copies, built to equal gymnasium-robotics' MaMuJoCo parallel_env exactly (see tests/test_envs_*.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import gymnasium
import mujoco
import numpy as np
from gymnasium.utils import seeding

from madpo.envs._mamujoco import MultiAgentMujocoEnv, build_obs
from madpo.envs.catalog import ACTION_MAPS, OBS_MODES, check_scenario
from madpo.envs.robots import ROBOTS, Locomotion
from madpo.envs.scenarios import (
    agent_joint_names,
    check_int,
    reference_env,
    specialization_order,
    split_name,
)
from madpo.envs.vec_state import PHYSICS_STATE, check_saved, restore_copies, save_copies


@dataclass
class VecStep:
    """What one `MaMuJoCoVecEnv.step` returns; arrays are batched over env copies (first axis).

    For copies that finished this step, `obs`/`state` are already those of the next episode, and
    `final_obs`/`final_state` hold the last observation of the finished one (for bootstrapping on a time
    limit). Rows of copies that did not finish are equal in both; they may be the same arrays.
    """

    obs: list[np.ndarray]
    state: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    final_obs: list[np.ndarray]
    final_state: np.ndarray
    episodes: list[tuple[int, float, int]]


class MaMuJoCoVecEnv:
    """Vector env over `n_envs` copies of one scenario; see madpo.envs.make_vec_env for the arguments.

    Attributes: n_agents, n_envs, obs_dims, act_dims, state_dim, act_low / act_high (per agent, float32),
    agent_names, agent_joint_names (the MuJoCo joints each agent's action components drive, in order),
    agent_act_ids (their actuator indices), action_spaces, default_order, specialization_order,
    copy_seeds, model, datas.
    """

    def __init__(
        self,
        name: str,
        n_envs: int = 20,
        obs_mode: str = "global",
        agent_obsk: int = 1,
        seed: int = 0,
        max_episode_steps: int = 1000,
        action_map: str = "clip",
    ):
        check_scenario(name)
        self.n_envs = check_int("n_envs", n_envs, 1)
        if action_map not in ACTION_MAPS:
            raise ValueError(f"action_map must be one of {', '.join(ACTION_MAPS)}, got {action_map!r}")
        self.action_map = action_map
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {', '.join(OBS_MODES)}, got {obs_mode!r}")
        self.name = name
        self.obs_mode = obs_mode
        self.agent_obsk = check_int("agent_obsk", agent_obsk, 0)
        self.max_episode_steps = check_int("max_episode_steps", max_episode_steps, 1)
        seed = check_int("seed", seed, 0)

        reference = reference_env(name, agent_obsk=self.agent_obsk, max_episode_steps=self.max_episode_steps)
        try:
            self._init_from_reference(reference)
        finally:
            reference.close()
        self.seed(seed)
        self._needs_reset = True

    # ---- construction -----------------------------------------------------------------------------------
    def _init_from_reference(self, reference: MultiAgentMujocoEnv) -> None:
        robot, _ = split_name(self.name)
        gym_env = reference.single_agent_env.unwrapped
        self.rules: Locomotion = ROBOTS[robot](gym_env)
        self.model = gym_env.model
        self.frame_skip = self.rules.frame_skip
        layout = self.rules.layout

        partitions = reference.agent_action_partitions
        self.n_agents = len(partitions)
        self.agent_names = list(reference.possible_agents)
        self.agent_joint_names = agent_joint_names(reference)
        self.act_dims = [len(part) for part in partitions]
        act_ids = np.array([node.act_ids for part in partitions for node in part], dtype=np.intp)
        if sorted(act_ids.tolist()) != list(range(self.model.nu)):
            raise ValueError(
                f"scenario {self.name!r}: the partition does not cover every actuator exactly once"
            )
        # ctrl[:, act_ids[k]] = joint_action[:, k]  <=>  ctrl = joint_action[:, argsort(act_ids)]
        order = np.argsort(act_ids)
        self._ctrl_from_actions = None if np.array_equal(order, np.arange(len(order))) else order
        self.agent_act_ids = [[int(node.act_ids) for node in part] for part in partitions]
        ctrlrange = self.model.actuator_ctrlrange
        self._ctrl_low, self._ctrl_high = ctrlrange[:, 0].copy(), ctrlrange[:, 1].copy()
        # affine map: ctrl = centre + half_range * action takes [-1, 1] onto each actuator's range
        self._ctrl_centre = (self._ctrl_high + self._ctrl_low) / 2.0
        self._ctrl_half_range = (self._ctrl_high - self._ctrl_low) / 2.0
        self.act_low = [ctrlrange[ids, 0].astype(np.float32) for ids in self.agent_act_ids]
        self.act_high = [ctrlrange[ids, 1].astype(np.float32) for ids in self.agent_act_ids]
        self.default_order = list(range(self.n_agents))
        self.specialization_order = specialization_order(self.agent_joint_names)

        self._state_columns = self.rules.state_columns()
        self.state_dim = len(self._state_columns)
        # Local observations: MaMuJoCo's own build_obs run once on arrays of raw-buffer column numbers gives,
        # per agent, which raw columns its observation consists of; a step is then one gather.
        index_data = SimpleNamespace(
            **{f: layout.columns(f).reshape(layout.shapes[f]) for f in layout.fields}
        )
        local_columns = [
            build_obs(
                index_data,
                reference.k_dicts[agent],
                reference.local_categories,
                reference.mujoco_globals,
                reference.global_categories,
                True,
            ).astype(np.intp)
            for agent in range(self.n_agents)
        ]
        self._local_columns = np.concatenate(local_columns)
        self._local_bounds = np.cumsum([0] + [len(c) for c in local_columns])
        if self.obs_mode == "global":
            self.obs_dims = [self.state_dim + self.n_agents] * self.n_agents
        else:
            self.obs_dims = [len(c) for c in local_columns]
        self._agent_id = np.eye(self.n_agents, dtype=np.float32)[:, None, :]

        n = self.n_envs
        self.datas = [mujoco.MjData(self.model) for _ in range(n)]
        self._raw = np.zeros((n, layout.width))
        self._x = np.zeros(n)
        self._steps = np.zeros(n, dtype=np.int64)
        self._episode_return = np.zeros(n)
        # Per copy, (destination row view, MjData array) pairs copied after every physics step.
        self._gathers = [
            [(self._raw[i, layout.slices[f]].reshape(layout.shapes[f]), getattr(d, f)) for f in layout.fields]
            for i, d in enumerate(self.datas)
        ]
        self._ctrl_views = [d.ctrl for d in self.datas]

    @property
    def action_spaces(self) -> list[gymnasium.spaces.Box]:
        """Each agent's action space (one copy), as gymnasium-robotics' parallel_env defines it."""
        return [
            gymnasium.spaces.Box(lo, hi, dtype=np.float32)
            for lo, hi in zip(self.act_low, self.act_high, strict=True)
        ]

    def seed(self, seed: int) -> None:
        """Seed every copy's reset noise; copy i gets `copy_seeds[i]`, drawn from one SeedSequence(seed)."""
        seed = check_int("seed", seed, 0)
        self.copy_seeds = [int(s) for s in np.random.SeedSequence(seed).generate_state(self.n_envs)]
        # Same generator as gymnasium's env.reset(seed=s), so a copy reproduces the single env exactly.
        self._rngs = [seeding.np_random(s)[0] for s in self.copy_seeds]

    # ---- observations -----------------------------------------------------------------------------------
    def _state64(self) -> np.ndarray:
        state = self._raw[:, self._state_columns]
        self.rules.clip_state(state)
        return state

    def _observe(self) -> tuple[list[np.ndarray], np.ndarray]:
        state = self._state64().astype(np.float32)
        if self.obs_mode == "global":
            obs = np.empty((self.n_agents, self.n_envs, self.state_dim + self.n_agents), dtype=np.float32)
            obs[:, :, : self.state_dim] = state
            obs[:, :, self.state_dim :] = self._agent_id
            return list(obs), state
        local = self._raw[:, self._local_columns].astype(np.float32)
        b = self._local_bounds
        return [local[:, b[k] : b[k + 1]] for k in range(self.n_agents)], state

    # ---- reset ------------------------------------------------------------------------------------------
    def _reset_copy(self, i: int) -> None:
        """gymnasium's MujocoEnv.reset for copy i: mj_resetData, reset noise, set qpos/qvel, mj_forward."""
        data = self.datas[i]
        mujoco.mj_resetData(self.model, data)
        qpos, qvel = self.rules.reset_qpos_qvel(self._rngs[i])
        data.qpos[:] = qpos
        data.qvel[:] = qvel
        mujoco.mj_forward(self.model, data)
        for dst, src in self._gathers[i]:
            dst[...] = src
        self._steps[i] = 0
        self._episode_return[i] = 0.0

    def reset(self, seed: int | None = None) -> tuple[list[np.ndarray], np.ndarray]:
        """Start a new episode in every copy; returns (per-agent obs, state)."""
        if seed is not None:
            self.seed(seed)
        for i in range(self.n_envs):
            self._reset_copy(i)
        self.rules.clip_raw(self._raw)
        self._x = self.rules.x_position(self._raw)
        self._needs_reset = False
        return self._observe()

    # ---- step -------------------------------------------------------------------------------------------
    def to_ctrl(self, actions: list[np.ndarray]) -> np.ndarray:
        """The MuJoCo controls [n_envs, nu] that per-agent actions become: checked, mapped, clipped."""
        return self._controls(actions)[0]

    def _controls(self, actions: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(controls the physics gets, controls the control cost is charged on), both [n_envs, nu].

        action_map "clip": actions are actuator controls, clipped to the ranges first, and the cost is
        charged on the clipped values. "affine" (HARL's NormalizedActions): [-1, 1] maps onto each range;
        MuJoCo's ctrllimited clamp limits what the physics sees, and the cost is charged on the mapped,
        unclipped control, as gymnasium charges the action it was given.
        """
        if len(actions) != self.n_agents:
            raise ValueError(f"{self.name}: expected actions for {self.n_agents} agents, got {len(actions)}")
        try:
            joint = np.concatenate(actions, axis=1, dtype=np.float64)
            shapes_ok = joint.shape[0] == self.n_envs and [a.shape[1] for a in actions] == self.act_dims
        except (ValueError, IndexError):  # includes numpy AxisError
            shapes_ok = False
        if not shapes_ok:
            shapes = ", ".join(str(tuple(np.shape(a))) for a in actions)
            expected = ", ".join(str((self.n_envs, d)) for d in self.act_dims)
            raise ValueError(f"{self.name}: action shapes {shapes} do not match {expected}")
        if not np.isfinite(joint).all():
            raise ValueError(f"{self.name}: actions contain NaN or infinite values")
        ctrl = joint if self._ctrl_from_actions is None else joint[:, self._ctrl_from_actions]
        charged = None
        if self.action_map == "affine":
            ctrl *= self._ctrl_half_range
            ctrl += self._ctrl_centre
            charged = ctrl.copy()
        # maximum/minimum rather than np.clip: the same result for finite values, without clip's overhead.
        np.maximum(ctrl, self._ctrl_low, out=ctrl)
        np.minimum(ctrl, self._ctrl_high, out=ctrl)
        return ctrl, ctrl if charged is None else charged

    def step(self, actions: list[np.ndarray]) -> VecStep:
        """Apply per-agent actions ([n_envs, act_dims[i]] each, mapped by `action_map`) to every copy."""
        if self._needs_reset:
            raise RuntimeError(f"{self.name}: call reset() before step()")
        ctrl, charged = self._controls(actions)
        model, frame_skip, rules = self.model, self.frame_skip, self.rules
        mj_step = mujoco.mj_step
        rne = mujoco.mj_rnePostConstraint if rules.needs_rne_post_constraint else None
        for data, ctrl_view, row, gathers in zip(
            self.datas, self._ctrl_views, ctrl, self._gathers, strict=True
        ):
            ctrl_view[:] = row
            mj_step(model, data, frame_skip)
            if rne is not None:
                # As gymnasium does after each step: contact forces (cfrc_ext) are computed only by this call.
                rne(model, data)
            for dst, src in gathers:
                dst[...] = src
        raw = self._raw
        rules.clip_raw(raw)
        x_after = rules.x_position(raw)
        reward = rules.reward(self._x, x_after, charged, raw)
        terminated = rules.terminated(raw)
        self._x = x_after
        self._steps += 1
        self._episode_return += reward
        truncated = self._steps >= self.max_episode_steps

        obs, state = self._observe()
        done = terminated | truncated
        if not done.any():
            return VecStep(obs, state, reward.astype(np.float32), terminated, truncated, obs, state, [])
        finished = np.flatnonzero(done)
        episodes = [(int(i), float(self._episode_return[i]), int(self._steps[i])) for i in finished]
        for i in finished:
            self._reset_copy(int(i))
        rules.clip_raw(raw)
        self._x[finished] = rules.x_position(raw)[finished]
        next_obs, next_state = self._observe()
        return VecStep(
            next_obs, next_state, reward.astype(np.float32), terminated, truncated, obs, state, episodes
        )

    # ---- checkpoints ------------------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything needed to continue bit for bit: physics of every copy, counters, returns, RNG states."""
        return save_copies(self.name, self.model, self.datas, self._rngs) | {
            "raw": self._raw.copy(),
            "x": self._x.copy(),
            "steps": self._steps.copy(),
            "episode_return": self._episode_return.copy(),
            "copy_seeds": list(self.copy_seeds),
            "needs_reset": self._needs_reset,
        }

    def set_state(self, state: dict) -> None:
        """Restore what get_state returned (same scenario and n_envs); raises ValueError naming a mismatch."""
        size = mujoco.mj_stateSize(self.model, PHYSICS_STATE)
        shapes = {
            "physics": (self.n_envs, size),
            "raw": self._raw.shape,
            "x": self._x.shape,
            "steps": self._steps.shape,
            "episode_return": self._episode_return.shape,
        }
        check_saved(state, self.name, self.n_envs, shapes)
        restore_copies(state, self.model, self.datas, self._rngs)
        self._raw[...] = state["raw"]
        self._x = np.array(state["x"], dtype=np.float64)
        self._steps[...] = state["steps"]
        self._episode_return[...] = state["episode_return"]
        self.copy_seeds = list(state["copy_seeds"])
        self._needs_reset = bool(state["needs_reset"])

    def close(self) -> None:
        self.datas = []
        self._gathers = []
        self._ctrl_views = []
        self._needs_reset = True
