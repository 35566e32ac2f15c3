"""Deterministic evaluation, as the official HARL runs report it: every agent plays its mean action.

Every `eval.interval` iterations (HARL: 25) and after the last one, `eval.episodes` episodes (HARL: 20)
are played on `eval.n_envs` environment copies (HARL: 10) of their own. Their seeds come from the run's
seed, a stream of their own and the iteration, so they are apart from the training copies' and each
evaluation is a function of the policies alone: it draws from no generator the training uses, so it
leaves training bit-identical, and a run resumed from a checkpoint repeats it exactly.

Each copy plays its share of the episodes (episodes / copies, the remainder to the first copies) and
its later episodes are ignored. HARL instead counts the first episodes to finish on any copy, which
favours short episodes when some terminate early.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig

from madpo import envs
from madpo import metrics as M
from madpo.algos.base import Diverged, EnvSpec
from madpo.nets import GaussianActor, StackedActors, non_finite_actions
from madpo.observations import Observations

EVAL_STREAM = 0x6576616C  # "eval": the seed stream of evaluation copies, apart from the training copies'


def eval_seed(run_seed: int, iteration: int) -> int:
    """The seed of the evaluation after `iteration` of the run seeded `run_seed`."""
    return int(np.random.SeedSequence([run_seed % 2**32, EVAL_STREAM, iteration]).generate_state(1)[0])


def is_due(cfg: DictConfig, iteration: int, n_iterations: int) -> bool:
    """Whether the run evaluates after `iteration`: every eval.interval iterations (0: never), and last."""
    interval = cfg.eval.interval
    return interval > 0 and (iteration % interval == 0 or iteration + 1 == n_iterations)


@dataclass
class Evaluation:
    """The episodes of one evaluation, in copy order."""

    returns: list[float]
    lengths: list[int]

    def record(self, iteration: int, env_steps: int, seconds: float) -> dict[str, Any]:
        """The eval-topic record: return statistics over the episodes, their mean length, the time."""
        returns = np.asarray(self.returns)
        return {
            M.ITERATION: iteration,
            M.ENV_STEPS: env_steps,
            M.EVAL_RETURN: float(returns.mean()),
            M.EVAL_RETURN_STD: float(returns.std()),
            M.EVAL_RETURN_MIN: float(returns.min()),
            M.EVAL_RETURN_MAX: float(returns.max()),
            M.EVAL_LENGTH: float(np.mean(self.lengths)),
            M.EVAL_EPISODES: len(self.returns),
            M.EVAL_TIME: seconds,
        }


class Evaluator:
    """The run's evaluation copies; `evaluate(actors, iteration)` plays one evaluation on them."""

    def __init__(self, cfg: DictConfig, spec: EnvSpec, episodes: int | None = None):
        env = cfg.env
        self.episodes = int(cfg.eval.episodes if episodes is None else episodes)
        if self.episodes < 1:
            raise ValueError(f"an evaluation needs at least one episode, got {self.episodes}")
        self.seed = int(cfg.seed)
        n_envs = min(int(cfg.eval.n_envs), self.episodes)
        self.venv = envs.make_vec_env(
            env.name,
            n_envs=n_envs,
            obs_mode=env.obs_mode,
            agent_obsk=env.agent_obsk,
            seed=eval_seed(self.seed, 0),
            max_episode_steps=env.max_episode_steps,
            action_map=cfg.train.action_map,
        )
        self.current = Observations(self.venv, spec.obs_dim, spec.state_dim, cfg.train.obs_standardize)
        self.lr_hint = f"train.actor_lr={cfg.train.actor_lr:g}"
        # copy i plays quota[i] episodes
        self.quota = [self.episodes // n_envs + (i < self.episodes % n_envs) for i in range(n_envs)]

    def evaluate(self, actors: list[GaussianActor], iteration: int) -> Evaluation:
        """Play every copy's share of episodes with each agent's mean action."""
        policy = StackedActors(actors)
        self.current.set_current(*self.venv.reset(seed=eval_seed(self.seed, iteration)))
        found: list[list[tuple[float, int]]] = [[] for _ in self.quota]
        remaining = sum(self.quota)
        with torch.inference_mode():
            while remaining:
                mean = policy.mean(self.current.obs)
                if not torch.isfinite(mean).all():
                    obs = self.current.obs
                    raise Diverged(non_finite_actions(actors, obs, mean, policy.std, self.lr_hint))
                step = self.venv.step(list(mean.numpy()))
                self.current.set_current(step.obs, step.state)
                for copy, ret, length in step.episodes:
                    if len(found[copy]) < self.quota[copy]:
                        found[copy].append((ret, length))
                        remaining -= 1
        episodes = [episode for per_copy in found for episode in per_copy]
        return Evaluation([ret for ret, _ in episodes], [length for _, length in episodes])

    def close(self) -> None:
        self.venv.close()
