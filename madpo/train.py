"""The training loop, the one entry the harness uses: `train_run(cfg, run_dir, sink)`.

Each iteration: collect n_envs x rollout_steps samples with the current policies, compute GAE (values
denormalised, bootstrapping V(final state) on truncation and 0 on termination), `algo.update(batch)`,
log one iteration record and one record per finished episode, every eval.interval iterations a
deterministic evaluation (madpo/evaluate.py), checkpoint, report progress.
Everything an algorithm does differently lives in madpo/algos/<name>.py.
"""

from __future__ import annotations

import importlib.metadata
import math
import platform
import random
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch import Tensor

from madpo import checkpoint, envs
from madpo import metrics as M
from madpo.algos import UnknownAlgorithm, make_algorithm
from madpo.algos.base import Algorithm, Diverged, NonFiniteLoss
from madpo.buffer import RolloutBuffer
from madpo.config import to_yaml, upgrade_resolved
from madpo.data import EnvSpec
from madpo.evaluate import Evaluator, is_due, save_policies
from madpo.nets import StackedActors, gaussian_log_prob, non_finite_actions
from madpo.observations import Observations
from madpo.run_files import CHECKPOINT_FILE
from madpo.sink import TOPIC_EPISODE, TOPIC_EVAL, TOPIC_ITERATION, MetricSink

CHECKPOINT_FORMAT = 2  # 2: digest header, weights-only body (madpo.checkpoint)
# Config groups that may change between attempts of one run (extend the budget, log or evaluate more
# often): none of them changes the training computation (evaluation has its own env copies and seeds).
RESUMABLE_CHANGES = ("budget", "log", "eval")


class TrainingError(RuntimeError):
    """A run cannot go on; the message is one line, e.g. 'iteration 12: loss/policy of agent 2 is nan'."""


def iterations_for(cfg: DictConfig) -> int:
    return math.ceil(cfg.budget.total_steps / (cfg.train.n_envs * cfg.train.rollout_steps))


def env_spec(venv: Any, action_map: str = "clip") -> EnvSpec:
    if len(set(venv.act_dims)) != 1:
        raise TrainingError(f"agents have different action sizes {venv.act_dims}; all must be equal")
    if action_map == "affine":  # the policy's [-1, 1] is mapped onto the actuator ranges
        low = [[-1.0] * d for d in venv.act_dims]
        high = [[1.0] * d for d in venv.act_dims]
    else:
        low = [[float(x) for x in lo] for lo in venv.act_low]
        high = [[float(x) for x in hi] for hi in venv.act_high]
    return EnvSpec(
        n_agents=venv.n_agents,
        obs_dim=max(venv.obs_dims),
        act_dim=venv.act_dims[0],
        state_dim=venv.state_dim,
        default_order=list(venv.default_order),
        specialization_order=list(venv.specialization_order),
        act_low=low,
        act_high=high,
    )


class Collector:
    """Steps the vector env with the current policies, writing straight into a preallocated buffer."""

    def __init__(self, venv: Any, spec: EnvSpec, cfg: DictConfig, seed: int):
        self.venv, self.spec = venv, spec
        self.buffer = RolloutBuffer(
            spec.n_agents, cfg.train.rollout_steps, venv.n_envs, spec.obs_dim, spec.act_dim, spec.state_dim
        )
        self.current = Observations(venv, spec.obs_dim, spec.state_dim, cfg.train.obs_standardize)
        self.obs, self.state = self.current.obs, self.current.state  # the current obs (zero-padded), state
        self.standardize = self.current.standardize
        self.generator = torch.Generator().manual_seed(seed)  # action noise
        self.lr_hint = f"train.actor_lr={cfg.train.actor_lr:g}"

    def set_current(self, obs: list[np.ndarray], state: np.ndarray) -> None:
        self.current.set_current(obs, state)

    def collect(self, algo: Algorithm, env_steps_before: int) -> list[tuple[int, float, int]]:
        """Fill the buffer; return finished episodes as (env steps at their end, return, length)."""
        buf, venv, n_envs = self.buffer, self.venv, self.venv.n_envs
        policy = StackedActors(algo.actors)
        buf.log_std.copy_(policy.log_std[:, 0])
        episodes: list[tuple[int, float, int]] = []
        truncations: list[tuple[int, Tensor, Tensor]] = []  # (step, envs, their final states)
        with torch.inference_mode():
            for t in range(buf.steps):
                buf.obs[:, t] = self.obs
                buf.state[t] = self.state
                mean = policy.mean(self.obs)
                actions = mean + policy.std * torch.randn(mean.shape, generator=self.generator)
                if not torch.isfinite(actions).all():
                    raise Diverged(non_finite_actions(algo.actors, self.obs, mean, policy.std, self.lr_hint))
                buf.means[:, t] = mean
                buf.actions[:, t] = actions
                step = venv.step(list(actions.numpy()))
                self.set_current(step.obs, step.state)
                buf.rewards_np[t] = step.reward
                buf.terminated_np[t] = step.terminated
                buf.truncated_np[t] = step.truncated
                cut = np.flatnonzero(step.truncated & ~step.terminated)
                if cut.size:
                    final_state = self.standardize(step.final_state[cut])
                    final = torch.from_numpy(np.ascontiguousarray(final_state, dtype=np.float32))
                    truncations.append((t, torch.from_numpy(cut), final))
                steps_now = env_steps_before + (t + 1) * n_envs
                episodes += [(steps_now, float(ret), int(length)) for _, ret, length in step.episodes]
            # Neither the log-densities nor the critic's values steer the rollout, so each is computed once
            # for the whole rollout rather than once per step: one call where there were `steps`.
            buf.log_probs.copy_(gaussian_log_prob(buf.actions, buf.means, policy.log_std.unsqueeze(1)))
            visited = buf.state.reshape(-1, buf.state.shape[-1])
            values = algo.critic(torch.cat([visited, self.state, *(final for _, _, final in truncations)]))
            sizes = [visited.shape[0], n_envs, *(len(cut_envs) for _, cut_envs, _ in truncations)]
            of_visited, of_last, *of_finals = values.split(sizes)
            buf.values.copy_(of_visited.reshape(buf.values.shape))
            buf.last_values.copy_(of_last)
            for (t, cut_envs, _), of_final in zip(truncations, of_finals, strict=True):
                buf.truncation_values[t, cut_envs] = of_final
        return episodes

    def state_dict(self) -> dict[str, Any]:
        return {"obs": self.obs.clone(), "state": self.state.clone(), "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.obs.copy_(state["obs"])
        self.state.copy_(state["state"])
        self.generator.set_state(state["generator"])


def versions() -> dict[str, str]:
    found = {"python": platform.python_version()}
    for package in ("madpo", "torch", "numpy", "mujoco", "gymnasium", "gymnasium-robotics", "omegaconf"):
        try:
            found[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            found[package] = "not installed"
    return found


def run_identity(cfg: DictConfig) -> str:
    """The config minus what may change on resume: a resumed run must be the same computation."""
    data = OmegaConf.to_container(cfg, resolve=True)
    return OmegaConf.to_yaml({k: v for k, v in data.items() if k not in RESUMABLE_CHANGES}, sort_keys=True)


def _same_run(identity: Any, cfg: DictConfig) -> bool:
    """Whether a checkpoint's identity is `cfg`'s run, also when written under an older config layout."""
    current = run_identity(cfg)
    if identity == current:
        return True
    try:
        older = OmegaConf.to_container(OmegaConf.create(identity), resolve=False)
    except Exception:  # noqa: BLE001 -- not a config's YAML: not this run (the caller says so in one line)
        return False
    return isinstance(older, dict) and run_identity(OmegaConf.create(upgrade_resolved(older))) == current


def _load_checkpoint(path: Path, cfg: DictConfig) -> dict[str, Any]:
    try:
        payload = checkpoint.load(path)
    except checkpoint.CheckpointError as exc:
        raise TrainingError(str(exc)) from None
    if payload.get("format") != CHECKPOINT_FORMAT:
        raise TrainingError(f"{path}: not a madpo checkpoint of format {CHECKPOINT_FORMAT}")
    if not _same_run(payload.get("identity"), cfg):
        raise TrainingError(
            f"{path}: written by a run with a different config (only budget.*, eval.* and log.* may "
            "change on resume); use another run directory"
        )
    return payload


def _seed_everything(seed: int) -> list[int]:
    """Seed the global generators and derive independent seeds for the run's own generators."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    return [int(s) for s in np.random.SeedSequence(seed % 2**32).generate_state(2)]


def _mean_or_none(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def train_run(
    cfg: DictConfig,
    run_dir: Path,
    sink: MetricSink,
    on_progress: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Train one resolved config into `run_dir`, resuming from run_dir/checkpoint.pt when present.

    Returns a summary: iterations, env_steps, resumed_from (iteration or None), final episode return.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = run_dir / CHECKPOINT_FILE
    payload = _load_checkpoint(ckpt_path, cfg) if ckpt_path.exists() else None
    venv, algo, collector = build(cfg)
    evaluator = None
    try:
        if cfg.eval.interval > 0:
            evaluator = Evaluator(cfg)
        start = 0
        if payload is None:
            collector.set_current(*venv.reset())
        else:
            start = payload["next_iteration"]
            algo.load_state_dict(payload["algo"])
            collector.load_state_dict(payload["collector"])
            if start < iterations_for(cfg):  # a finished run steps no env: its copies need not come back
                try:
                    venv.set_state(payload["env"])
                except ValueError as exc:  # the saved env state cannot be restored: one line
                    raise TrainingError(f"{ckpt_path}: {exc}") from None
            random.setstate(payload["python_rng"])
            np.random.set_state(payload["numpy_rng"])
            torch.set_rng_state(payload["torch_rng"])
        return _loop(cfg, run_dir, sink, on_progress, venv, algo, collector, evaluator, start)
    finally:
        venv.close()
        if evaluator is not None:
            evaluator.close()


def build(cfg: DictConfig) -> tuple[Any, Algorithm, Collector]:
    """Seed everything and make the run's vector env, algorithm and collector (env not yet reset)."""
    torch.set_num_threads(cfg.torch_threads)
    algo_seed, noise_seed = _seed_everything(cfg.seed)
    env = cfg.env
    try:
        venv = envs.make_vec_env(
            env.name,
            n_envs=cfg.train.n_envs,
            obs_mode=env.obs_mode,
            agent_obsk=env.get("agent_obsk", 1),  # only scenarios with neighbourhoods have the key
            seed=cfg.seed,
            max_episode_steps=env.max_episode_steps,
            action_map=cfg.train.action_map,
            env_config=env,
        )
    except envs.ScenarioError as exc:  # e.g. env=pettingzoo's factory cannot be imported: one line
        raise TrainingError(str(exc)) from None
    try:
        spec = env_spec(venv, cfg.train.action_map)
        try:
            algo = make_algorithm(cfg, spec, algo_seed)
        except UnknownAlgorithm as exc:
            raise TrainingError(str(exc)) from None
        return venv, algo, Collector(venv, spec, cfg, noise_seed)
    except BaseException:
        venv.close()
        raise


def run_iteration(
    cfg: DictConfig, algo: Algorithm, collector: Collector, iteration: int
) -> tuple[dict[str, float], list[tuple[int, float, int]]]:
    """One iteration: rollout, GAE, update. Returns (diagnostics, finished episodes)."""
    t0 = time.perf_counter()
    episodes = collector.collect(algo, iteration * collector.buffer.steps * collector.buffer.n_envs)
    t1 = time.perf_counter()
    batch = collector.buffer.batch(algo.value_norm.denormalize, cfg.train.gamma, cfg.train.gae_lambda)
    diagnostics = {
        M.VALUE_MEAN: algo.value_norm.denormalize(batch.value_preds).mean().item(),
        M.ADVANTAGE_STD: batch.advantages.std().item(),
    }
    diagnostics |= algo.update(batch)
    diagnostics |= {M.ROLLOUT_TIME: t1 - t0, M.UPDATE_TIME: time.perf_counter() - t1}
    return diagnostics, episodes


def _loop(
    cfg: DictConfig,
    run_dir: Path,
    sink: MetricSink,
    on_progress: Callable[[dict[str, Any]], None] | None,
    venv: Any,
    algo: Algorithm,
    collector: Collector,
    evaluator: Evaluator | None,
    start: int,
) -> dict[str, Any]:
    batch_size = venv.n_envs * cfg.train.rollout_steps
    n_iterations = iterations_for(cfg)
    sink.begin(start)
    sink.set_metadata("config", {"yaml": to_yaml(cfg)})
    sink.set_metadata("versions", versions())
    wall0, cpu0 = time.perf_counter(), time.process_time()
    last_return = None
    for iteration in range(start, n_iterations):
        t0 = time.perf_counter()
        try:
            diagnostics, episodes = run_iteration(cfg, algo, collector, iteration)
        except NonFiniteLoss as exc:
            sink.flush()
            # With no term to blame, the usual cause is a step too large for the network.
            hint = "" if exc.cause else f"; likely cause: too large a step ({collector.lr_hint}; lower it)"
            raise TrainingError(f"iteration {iteration}: {exc}{hint}") from None
        except Diverged as exc:
            sink.flush()
            raise TrainingError(f"iteration {iteration}: {exc}") from None
        env_steps = (iteration + 1) * batch_size
        returns = [ret for _, ret, _ in episodes]
        last_return = _mean_or_none(returns) if returns else last_return
        for steps_at_end, ret, length in episodes:
            sink.write(
                TOPIC_EPISODE,
                {M.ITERATION: iteration, M.ENV_STEPS: steps_at_end, M.RETURN: ret, M.LENGTH: length},
            )
        record = {
            M.ITERATION: iteration,
            M.ENV_STEPS: env_steps,
            M.WALL_TIME: time.perf_counter() - wall0,
            M.CPU_TIME: time.process_time() - cpu0,
            M.STEPS_PER_S: batch_size / (time.perf_counter() - t0),
            M.EPISODE_RETURN: _mean_or_none(returns),
            M.EPISODE_LENGTH: _mean_or_none([float(length) for _, _, length in episodes]),
            **algo.learning_rates(),
            **diagnostics,
        }
        sink.write(TOPIC_ITERATION, record)
        if evaluator is not None and is_due(cfg, iteration, n_iterations):
            t_eval = time.perf_counter()
            try:
                evaluation = evaluator.evaluate(algo.actors, iteration)
            except Diverged as exc:
                sink.flush()
                raise TrainingError(f"iteration {iteration}, evaluation: {exc}") from None
            sink.write(TOPIC_EVAL, evaluation.record(iteration, env_steps, time.perf_counter() - t_eval))
            save_policies(run_dir, iteration, env_steps, algo.actors, cfg.log.keep_checkpoints)
        sink.flush()
        if (iteration + 1) % cfg.log.checkpoint_every == 0 or iteration + 1 == n_iterations:
            checkpoint.save(
                run_dir / CHECKPOINT_FILE,
                {
                    "format": CHECKPOINT_FORMAT,
                    "identity": run_identity(cfg),
                    "next_iteration": iteration + 1,
                    "algo": algo.state_dict(),
                    "collector": collector.state_dict(),
                    "env": venv.get_state(),
                    "python_rng": random.getstate(),
                    "numpy_rng": np.random.get_state(),
                    "torch_rng": torch.get_rng_state(),
                },
            )
        if on_progress is not None:
            on_progress(
                {
                    "iteration": iteration + 1,
                    "iterations": n_iterations,
                    "env_steps": env_steps,
                    "total_steps": n_iterations * batch_size,
                    M.EPISODE_RETURN: record[M.EPISODE_RETURN],
                    M.STEPS_PER_S: record[M.STEPS_PER_S],
                    M.WALL_TIME: record[M.WALL_TIME],
                }
            )
    return {
        "iterations": n_iterations,
        "env_steps": n_iterations * batch_size,
        "resumed_from": start or None,
        "final_episode_return": last_return,
    }
