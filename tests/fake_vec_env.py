"""A tiny analytic multi-agent vector env with the madpo.envs contract, for fast trainer tests.

Three agents steer a shared 6-d state towards the origin; reward is minus the squared distance. Episodes
end by time limit (truncation) or when the state leaves a ball (termination), so both bootstrap paths run.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np


class FakeVecEnv:
    n_agents = 3
    obs_dims = [7, 7, 5]
    act_dims = [2, 2, 2]
    state_dim = 6
    agent_names = ["a0", "a1", "a2"]
    agent_joint_names = [["j0", "j1"], ["j2", "j3"], ["j4", "j5"]]
    default_order = [0, 1, 2]
    specialization_order = [0, 2, 1]

    def __init__(self, n_envs: int = 2, seed: int = 0, max_episode_steps: int = 30, **_: Any):
        self.n_envs = n_envs
        self.max_episode_steps = max_episode_steps
        self.act_low = [np.full(2, -1.0, np.float32) for _ in range(3)]
        self.act_high = [np.full(2, 1.0, np.float32) for _ in range(3)]
        self.rng = np.random.default_rng(seed)
        self.x = np.zeros((n_envs, 6))
        self.t = np.zeros(n_envs, dtype=np.int64)
        self.ret = np.zeros(n_envs)
        self.closed = False

    def _obs(self, x: np.ndarray) -> list[np.ndarray]:
        parts = [x[:, :5], x[:, 1:6], x[:, ::2][:, :3]]
        out = []
        for i, p in enumerate(parts):
            extra = np.tile(np.eye(3)[i], (x.shape[0], 1))[:, : self.obs_dims[i] - p.shape[1]]
            out.append(np.concatenate([p, extra], axis=1).astype(np.float32))
        return out

    def _reset_rows(self, rows: np.ndarray) -> None:
        self.x[rows] = self.rng.uniform(-1, 1, size=(len(rows), 6))
        self.t[rows] = 0
        self.ret[rows] = 0.0

    def reset(self, seed: int | None = None) -> tuple[list[np.ndarray], np.ndarray]:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._reset_rows(np.arange(self.n_envs))
        return self._obs(self.x), self.x.astype(np.float32)

    def step(self, actions: list[np.ndarray]) -> SimpleNamespace:
        a = np.concatenate([np.clip(np.asarray(ai, dtype=np.float64), -1, 1) for ai in actions], axis=1)
        self.x = 0.9 * self.x + 0.3 * a + 0.05 * self.rng.standard_normal(self.x.shape)
        reward = -(self.x**2).sum(1)
        self.t += 1
        self.ret += reward
        terminated = (np.abs(self.x) > 2.5).any(1)
        truncated = self.t >= self.max_episode_steps
        done = terminated | truncated
        final_state = self.x.astype(np.float32).copy()
        final_obs = self._obs(self.x)
        episodes = [(int(i), float(self.ret[i]), int(self.t[i])) for i in np.flatnonzero(done)]
        if done.any():
            self._reset_rows(np.flatnonzero(done))
        return SimpleNamespace(
            obs=self._obs(self.x),
            state=self.x.astype(np.float32),
            reward=reward.astype(np.float32),
            terminated=terminated,
            truncated=truncated,
            final_state=final_state,
            final_obs=final_obs,
            episodes=episodes,
        )

    def get_state(self) -> dict[str, Any]:
        return {
            "x": self.x.copy(),
            "t": self.t.copy(),
            "ret": self.ret.copy(),
            "rng": self.rng.bit_generator.state,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self.x, self.t, self.ret = state["x"].copy(), state["t"].copy(), state["ret"].copy()
        self.rng.bit_generator.state = state["rng"]

    def close(self) -> None:
        self.closed = True


def make_fake_vec_env(name: str, n_envs: int = 20, seed: int = 0, max_episode_steps: int = 1000, **_: Any):
    return FakeVecEnv(n_envs=n_envs, seed=seed, max_episode_steps=min(max_episode_steps, 30))
