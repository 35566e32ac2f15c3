"""What the policies see: every agent's observation (zero-padded to the largest) and the critic's state.

One holder serves the training rollout (madpo/train.py Collector) and the deterministic evaluation
(madpo/evaluate.py), so both feed the networks the same inputs: with train.obs_standardize every row is
z-scored over its own entries, as HARL's MaMuJoCo wrapper does.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch


def standardize_rows(x: np.ndarray) -> np.ndarray:
    """Each row z-scored over its own entries, as HARL's MaMuJoCo wrapper does to every observation and state.

    np.std (population) as HARL; a constant row (std 0) becomes zeros instead of HARL's NaN.
    """
    x = np.asarray(x, dtype=np.float64)
    centred = x - x.mean(axis=-1, keepdims=True)
    std = centred.std(axis=-1, keepdims=True)
    return np.divide(centred, std, out=np.zeros_like(centred), where=std > 0)


def _unchanged(x: np.ndarray) -> np.ndarray:
    return x


class Observations:
    """The current observation [n_agents, n_envs, obs_dim] and state [n_envs, state_dim] of a vector env."""

    def __init__(self, venv: Any, obs_dim: int, state_dim: int, standardize: bool):
        self.obs_dims = list(venv.obs_dims)
        self.obs = torch.zeros(len(self.obs_dims), venv.n_envs, obs_dim)
        self.state = torch.zeros(venv.n_envs, state_dim)
        self.standardize = standardize_rows if standardize else _unchanged
        self.equal_obs_dims = len(set(self.obs_dims)) == 1  # global observations: one call for all agents

    def set_current(self, obs: list[np.ndarray], state: np.ndarray) -> None:
        obs_np = self.obs.numpy()
        if self.equal_obs_dims:
            obs_np[:] = self.standardize(np.stack(obs))
        else:
            for i, d in enumerate(self.obs_dims):
                obs_np[i, :, :d] = self.standardize(obs[i])
        self.state.numpy()[:] = self.standardize(state)
