"""Old-gym (0.21) API over gymnasium's MuJoCo envs, so HARL-era code runs without mujoco-py.

Scratch shim for a side-by-side run of hwdou6677/MADPO; not part of madpo.
"""
import gym
import gymnasium
import numpy as np

_V5 = {"HalfCheetah-v2": "HalfCheetah-v5", "Walker2d-v2": "Walker2d-v5", "Ant-v2": "Ant-v5"}


class OldApiMujoco(gym.Env):
    def __init__(self, name):
        self._g = gymnasium.make(_V5[name]).unwrapped
        b = self._g.action_space
        self.action_space = gym.spaces.Box(b.low, b.high, dtype=np.float32)
        o = self._g.observation_space
        self.observation_space = gym.spaces.Box(o.low, o.high, dtype=np.float64)
        self._seed = None

    def _get_obs(self):
        return self._g._get_obs()

    def seed(self, seed=None):
        self._seed = seed

    def reset(self):
        obs, _ = self._g.reset(seed=self._seed)
        self._seed = None
        return obs

    def step(self, action):
        obs, r, terminated, _trunc, info = self._g.step(action)
        return obs, r, terminated, info


class OldTimeLimit(gym.Wrapper):
    def __init__(self, env, max_episode_steps=1000):
        super().__init__(env)
        self._max_episode_steps = max_episode_steps
        self._elapsed = 0

    def reset(self, **kw):
        self._elapsed = 0
        return self.env.reset()

    def step(self, action):
        obs, r, done, info = self.env.step(action)
        self._elapsed += 1
        if self._elapsed >= self._max_episode_steps:
            info["TimeLimit.truncated"] = not done
            done = True
        return obs, r, done, info

    def seed(self, seed=None):
        self.env.seed(seed)


def make(name):
    return OldTimeLimit(OldApiMujoco(name))
