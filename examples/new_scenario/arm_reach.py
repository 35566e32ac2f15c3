"""ArmReach-2x1: a planar two-joint arm brings its fingertip to a target, one agent per joint.

A new scenario added from outside the package (see README.md beside this file). Agent 0 drives the shoulder,
agent 1 the elbow; both get the same reward, -|fingertip - target| - 0.01 |controls|^2 per step, so neither
can reach the target alone. Each episode draws a new target within reach. The model is the tiny MJCF
below; the vector env steps `n_envs` copies of it, one MjData each, with everything else batched numpy.

    MADPO_PLUGINS=examples/new_scenario/arm_reach.py madpo train env=ArmReach-2x1 budget=smoke
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from madpo import plugins
from madpo.envs import scenario_family
from madpo.envs.catalog import ACTION_MAPS, OBS_MODES
from madpo.envs.vec_env import VecStep
from madpo.envs.vec_state import PHYSICS_STATE, check_saved, restore_copies, save_copies

# conf/env/ArmReach-2x1.yaml beside this file: `env=ArmReach-2x1` composes it like a built-in scenario.
plugins.add_config_dir(Path(__file__).with_name("conf"))

NAME = "ArmReach-2x1"
LINK = 0.15  # each link's length, metres
MODEL_XML = f"""
<mujoco model="arm_reach">
  <option timestep="0.01"/>
  <worldbody>
    <light pos="0 0 1"/>
    <geom name="floor" type="plane" size="0.5 0.5 0.01" rgba="0.85 0.85 0.8 1"/>
    <body name="upper" pos="0 0 0.05">
      <joint name="shoulder" type="hinge" axis="0 0 1" damping="0.05"/>
      <geom type="capsule" fromto="0 0 0 {LINK} 0 0" size="0.015" contype="0" conaffinity="0"/>
      <body name="lower" pos="{LINK} 0 0">
        <joint name="elbow" type="hinge" axis="0 0 1" range="-150 150" damping="0.05"/>
        <geom type="capsule" fromto="0 0 0 {LINK} 0 0" size="0.012" contype="0" conaffinity="0"/>
        <site name="fingertip" pos="{LINK} 0 0" size="0.01"/>
      </body>
    </body>
    <body name="target" mocap="true" pos="{LINK} {LINK} 0.05">
      <geom type="sphere" size="0.015" contype="0" conaffinity="0" rgba="0.9 0.2 0.2 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder" gear="0.3" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="elbow" joint="elbow" gear="0.3" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
"""
FRAME_SKIP = 2  # physics steps per action: control at 50 Hz
CONTROL_COST = 0.01
RESET_NOISE = 0.1  # joint angles and velocities start uniform in +-this
TARGET_RADII = (0.05, 2 * LINK - 0.02)  # the target's distance from the shoulder, within reach
N_AGENTS = 2
# What the agents observe (the test checks every step against these):
# state (the critic's input): cos and sin of both joints, both joint velocities, the target (x, y) and
# fingertip - target (x, y); "global": the state and a one-hot agent id; "local": the agent's own joint
# (cos, sin, velocity), the target and fingertip - target.
STATE_DIM = 10
OBS_DIMS = {"global": [STATE_DIM + N_AGENTS] * N_AGENTS, "local": [7] * N_AGENTS}


@scenario_family("arm-reach", [NAME])
class ArmReachVecEnv:
    """`n_envs` copies of ArmReach-2x1, with the arguments of madpo.envs.make_vec_env."""

    def __init__(
        self,
        name: str,
        n_envs: int = 20,
        obs_mode: str = "global",
        agent_obsk: int = 1,  # neighbourhoods mean nothing for two joints: every agent sees its own joint
        seed: int = 0,
        max_episode_steps: int = 100,
        action_map: str = "clip",  # the controls' range is [-1, 1]: both maps are the identity and a clip
    ) -> None:
        if name != NAME:
            raise ValueError(f"{name!r} is not {NAME!r}")
        if obs_mode not in OBS_MODES or action_map not in ACTION_MAPS:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, action_map one of {ACTION_MAPS}")
        if n_envs < 1 or max_episode_steps < 1 or agent_obsk < 0:
            raise ValueError("n_envs and max_episode_steps must be >= 1, agent_obsk >= 0")
        self.name, self.n_envs, self.obs_mode = name, int(n_envs), obs_mode
        self.max_episode_steps = int(max_episode_steps)
        self.model = mujoco.MjModel.from_xml_string(MODEL_XML)
        self.datas = [mujoco.MjData(self.model) for _ in range(self.n_envs)]
        self.frame_skip = FRAME_SKIP

        # The interface the trainer reads (madpo.envs.catalog.VecEnv).
        self.n_agents = N_AGENTS
        self.act_dims = [1, 1]
        self.obs_dims = list(OBS_DIMS[obs_mode])
        self.state_dim = STATE_DIM
        self.act_low = [np.full(1, -1.0, dtype=np.float32) for _ in range(N_AGENTS)]
        self.act_high = [np.full(1, 1.0, dtype=np.float32) for _ in range(N_AGENTS)]
        self.default_order = [0, 1]
        self.specialization_order = [0, 1]  # two different joints: no roles to group

        self._tip = self.model.site("fingertip").id
        self._target_mocap = int(self.model.body_mocapid[self.model.body("target").id])
        self._targets = np.zeros((self.n_envs, 2))
        self._steps = np.zeros(self.n_envs, dtype=np.int64)
        self._episode_return = np.zeros(self.n_envs)
        self.seed(seed)
        self._needs_reset = True

    def seed(self, seed: int) -> None:
        """Copy i draws its resets from its own generator, seeded from one SeedSequence(seed)."""
        self.copy_seeds = [int(s) for s in np.random.SeedSequence(int(seed)).generate_state(self.n_envs)]
        self._rngs = [np.random.default_rng(s) for s in self.copy_seeds]

    # ---- observations ----------------------------------------------------------------------------
    def _state(self) -> np.ndarray:
        qpos = np.array([d.qpos for d in self.datas])
        qvel = np.array([d.qvel for d in self.datas])
        tip = np.array([d.site_xpos[self._tip, :2] for d in self.datas])
        return np.concatenate([np.cos(qpos), np.sin(qpos), qvel, self._targets, tip - self._targets], axis=1)

    def _observe(self, state64: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        state = state64.astype(np.float32)
        if self.obs_mode == "global":
            ids = np.eye(N_AGENTS, dtype=np.float32)
            obs = [
                np.concatenate([state, np.tile(ids[k], (self.n_envs, 1))], axis=1) for k in range(N_AGENTS)
            ]
        else:  # own joint's cos, sin, velocity (columns k, 2 + k, 4 + k), then target and fingertip offset
            obs = [state[:, [k, 2 + k, 4 + k, 6, 7, 8, 9]] for k in range(N_AGENTS)]
        return obs, state

    # ---- reset and step ------------------------------------------------------------------------------
    def _reset_copy(self, i: int) -> None:
        rng, data = self._rngs[i], self.datas[i]
        mujoco.mj_resetData(self.model, data)
        data.qpos[:] = rng.uniform(-RESET_NOISE, RESET_NOISE, size=self.model.nq)
        data.qvel[:] = rng.uniform(-RESET_NOISE, RESET_NOISE, size=self.model.nv)
        radius, angle = rng.uniform(*TARGET_RADII), rng.uniform(0.0, 2.0 * np.pi)
        self._targets[i] = radius * np.cos(angle), radius * np.sin(angle)
        data.mocap_pos[self._target_mocap, :2] = self._targets[i]
        mujoco.mj_forward(self.model, data)
        self._steps[i] = 0
        self._episode_return[i] = 0.0

    def reset(self, seed: int | None = None) -> tuple[list[np.ndarray], np.ndarray]:
        if seed is not None:
            self.seed(seed)
        for i in range(self.n_envs):
            self._reset_copy(i)
        self._needs_reset = False
        return self._observe(self._state())

    def step(self, actions: list[np.ndarray]) -> VecStep:
        if self._needs_reset:
            raise RuntimeError(f"{self.name}: call reset() before step()")
        if [np.shape(a) for a in actions] != [(self.n_envs, d) for d in self.act_dims]:
            raise ValueError(f"{self.name}: actions must be {N_AGENTS} arrays of shape ({self.n_envs}, 1)")
        ctrl = np.clip(np.concatenate(actions, axis=1).astype(np.float64), -1.0, 1.0)
        for data, row in zip(self.datas, ctrl, strict=True):
            data.ctrl[:] = row
            mujoco.mj_step(self.model, data, FRAME_SKIP)
            mujoco.mj_kinematics(self.model, data)  # the fingertip where the step left it
        state64 = self._state()
        obs, state = self._observe(state64)
        distance = np.linalg.norm(state64[:, 8:10], axis=1)
        reward = -distance - CONTROL_COST * np.square(ctrl).sum(axis=1)
        self._steps += 1
        self._episode_return += reward
        terminated = np.zeros(self.n_envs, dtype=bool)  # the arm cannot fail, only run out of time
        truncated = self._steps >= self.max_episode_steps
        finished = np.flatnonzero(truncated)
        episodes = [(int(i), float(self._episode_return[i]), int(self._steps[i])) for i in finished]
        if not episodes:
            return VecStep(obs, state, reward.astype(np.float32), terminated, truncated, obs, state, [])
        for i in finished:
            self._reset_copy(int(i))
        next_obs, next_state = self._observe(
            self._state()
        )  # the next episode's first observation where one ended
        return VecStep(
            next_obs, next_state, reward.astype(np.float32), terminated, truncated, obs, state, episodes
        )

    # ---- checkpoints ---------------------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        return save_copies(self.name, self.model, self.datas, self._rngs) | {
            "targets": self._targets.copy(),
            "steps": self._steps.copy(),
            "episode_return": self._episode_return.copy(),
            "copy_seeds": list(self.copy_seeds),
            "needs_reset": self._needs_reset,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        shapes = {
            "physics": (self.n_envs, mujoco.mj_stateSize(self.model, PHYSICS_STATE)),
            "targets": self._targets.shape,
            "steps": self._steps.shape,
            "episode_return": self._episode_return.shape,
        }
        check_saved(state, self.name, self.n_envs, shapes)
        restore_copies(state, self.model, self.datas, self._rngs, forward=True)
        self._targets[...] = state["targets"]
        self._steps[...] = state["steps"]
        self._episode_return[...] = state["episode_return"]
        self.copy_seeds = list(state["copy_seeds"])
        self._needs_reset = bool(state["needs_reset"])

    def close(self) -> None:
        self.datas = []
        self._needs_reset = True
