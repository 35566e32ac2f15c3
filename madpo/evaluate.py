"""Deterministic evaluation, as the official HARL runs report it: every agent plays its mean action.

Every `eval.interval` iterations (HARL: 25) and after the last one, `eval.episodes` episodes (HARL: 20)
are played on `eval.n_envs` environment copies (HARL: 10) of their own. Their seeds come from the run's
seed, a stream of their own and the iteration, so they are apart from the training copies' and each
evaluation is a function of the policies alone: it draws from no generator the training uses, so it
leaves training bit-identical, and a run resumed from a checkpoint repeats it exactly.

At every evaluation the trainer also keeps the policies it evaluated (`save_policies`: the newest
`log.keep_checkpoints` of them under run_dir/policies/), so `madpo eval` can replay a run's earlier
policies and not only its last checkpoint.

Each copy plays its share of the episodes (episodes / copies, the remainder to the first copies) and
its later episodes are ignored. HARL instead counts the first episodes to finish on any copy, which
favours short episodes when some terminate early.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig

from madpo import checkpoint, envs
from madpo import metrics as M
from madpo.algos.base import Diverged
from madpo.nets import GaussianActor, StackedActors, non_finite_actions
from madpo.observations import Observations
from madpo.run_files import POLICIES_DIR

POLICY_FORMAT = 1
_POLICY_FILE = re.compile(r"^iteration_(\d{6,})\.pt$")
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

    @property
    def mean_return(self) -> float:
        return float(np.mean(self.returns))

    @property
    def return_std(self) -> float:
        return float(np.std(self.returns))

    def record(self, iteration: int, env_steps: int, seconds: float) -> dict[str, Any]:
        """The eval-topic record: return statistics over the episodes, their mean length, the time."""
        returns = np.asarray(self.returns)
        return {
            M.ITERATION: iteration,
            M.ENV_STEPS: env_steps,
            M.EVAL_RETURN: self.mean_return,
            M.EVAL_RETURN_STD: self.return_std,
            M.EVAL_RETURN_MIN: float(returns.min()),
            M.EVAL_RETURN_MAX: float(returns.max()),
            M.EVAL_LENGTH: float(np.mean(self.lengths)),
            M.EVAL_EPISODES: len(self.returns),
            M.EVAL_TIME: seconds,
        }


class Evaluator:
    """The run's evaluation copies; `evaluate(actors, iteration)` plays one evaluation on them."""

    def __init__(self, cfg: DictConfig, episodes: int | None = None):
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
            agent_obsk=env.get("agent_obsk", 1),  # only scenarios with neighbourhoods have the key
            seed=eval_seed(self.seed, 0),
            max_episode_steps=env.max_episode_steps,
            action_map=cfg.train.action_map,
            env_config=env,
        )
        obs_dim = max(self.venv.obs_dims)  # zero-padded to the largest, as the rollout's
        self.current = Observations(self.venv, obs_dim, self.venv.state_dim, cfg.train.obs_standardize)
        self.lr_hint = f"train.actor_lr={cfg.train.actor_lr:g}"
        # copy i plays quota[i] episodes
        self.quota = [self.episodes // n_envs + (i < self.episodes % n_envs) for i in range(n_envs)]

    def evaluate(
        self, actors: list[GaussianActor], iteration: int, on_step: Callable[[], None] | None = None
    ) -> Evaluation:
        """Play every copy's share of episodes with each agent's mean action.

        `on_step` is called after every step while copy 0 still plays its share (madpo eval's video)."""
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
                if on_step is not None and len(found[0]) < self.quota[0]:
                    on_step()
                for copy, ret, length in step.episodes:
                    if len(found[copy]) < self.quota[copy]:
                        found[copy].append((ret, length))
                        remaining -= 1
        episodes = [episode for per_copy in found for episode in per_copy]
        return Evaluation([ret for ret, _ in episodes], [length for _, length in episodes])

    def close(self) -> None:
        self.venv.close()


def policy_path(run_dir: Path, iteration: int) -> Path:
    return Path(run_dir) / POLICIES_DIR / f"iteration_{iteration:06d}.pt"


def saved_policies(run_dir: Path) -> dict[int, Path]:
    """iteration -> file of every policy snapshot kept in run_dir, oldest first."""
    folder = Path(run_dir) / POLICIES_DIR
    found = {}
    if folder.is_dir():
        for path in folder.iterdir():
            match = _POLICY_FILE.match(path.name)
            if match:
                found[int(match.group(1))] = path
    return dict(sorted(found.items()))


def save_policies(
    run_dir: Path, iteration: int, env_steps: int, actors: list[GaussianActor], keep: int
) -> None:
    """Keep the agents' actors after `iteration` (weights only, with a digest), and only the newest `keep`."""
    if keep < 1:
        return
    path = policy_path(run_dir, iteration)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": POLICY_FORMAT,
        "iteration": iteration,
        "env_steps": env_steps,
        "actors": [actor.state_dict() for actor in actors],
    }
    checkpoint.save(path, payload)
    for old in list(saved_policies(run_dir).values())[:-keep]:
        old.unlink(missing_ok=True)


def load_policies(path: Path) -> dict[str, Any]:
    """A snapshot written by `save_policies`; CheckpointError (one line) when damaged or not one."""
    payload = checkpoint.load(path)
    if payload.get("format") != POLICY_FORMAT or not isinstance(payload.get("actors"), list):
        raise checkpoint.CheckpointError(f"{path}: not a madpo policy snapshot of format {POLICY_FORMAT}")
    return payload
