"""Any PettingZoo ParallelEnv with Box action spaces as a vector env: the scenario `pettingzoo`.

The env is built by the factory the run's config names, with keyword arguments from the config:

    madpo train env=pettingzoo env.factory=pettingzoo.sisl.multiwalker_v10:parallel_env \
        'env.kwargs={n_walkers: 2}'

`train.n_envs` copies are made (one factory call each) and stepped one after another in this process.
What the trainer sees:
- observations: env.obs_mode=local (the default here) gives each agent its own observation from the env,
  flattened; global gives the state plus a one-hot agent id, as the native MaMuJoCo scenarios do;
- the state (the critic's input): the env's `state()` when it has one, else every agent's observation
  joined in the env's agent order;
- the reward: the agents' shared reward when they all get the same one, else their mean;
- actions: each agent's Box read from the env. train.action_map=clip clips the policy's actions to the
  box; affine maps [-1, 1] onto it (finite bounds only) and clips, since a ParallelEnv's contract is
  actions inside its spaces (unlike the native MaMuJoCo affine map, which charges the control cost on
  the unclipped control);
- an episode ends when the env has no agents left, or after env.max_episode_steps steps (a time limit
  on top of the env's own). It is truncated when an agent was truncated or that limit was reached, and
  terminated when an agent was terminated: a time limit is bootstrapped, a termination is not. Agents
  that leave before the others get no more actions; their observation stays the last one they had and
  their reward is 0.

Seeding as the native vector envs: copy i is reset with seed copy_seeds[i] (drawn from one
SeedSequence(seed)) the first time, and without a seed afterwards, so it continues its own generator.
A checkpoint pickles the copies when their pickle brings them back as they are (same agents, same state());
many envs pickle by rebuilding themselves unreset (gymnasium's EzPickle: the Box2D and MuJoCo ones), and
then training goes on but the run cannot resume from its checkpoint (one line says so).
"""

from __future__ import annotations

import contextlib
import importlib
import pickle
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from madpo.envs.catalog import (
    ACTION_MAPS,
    OBS_MODES,
    PETTINGZOO_FACTORY,
    ScenarioError,
    family_of,
    pettingzoo_task,  # noqa: F401  (its home is the catalog; importable from here too)
)
from madpo.envs.scenarios import check_int
from madpo.envs.vec_env import VecStep

SCENARIO = "pettingzoo"


def load_factory(spec: Any, scenario: str = SCENARIO) -> Callable[..., Any]:
    """The callable `spec` ("package.module:function") names; ScenarioError (one line) when it cannot be."""
    if not isinstance(spec, str) or not spec.strip():
        where = "" if scenario == SCENARIO else f" (in its conf/env/{scenario}.yaml)"
        raise ScenarioError(
            f"env={scenario} needs env.factory=package.module:function{where} (a PettingZoo ParallelEnv "
            f"factory, e.g. pettingzoo.sisl.multiwalker_v10:parallel_env), got {spec!r}"
        )
    module_name, colon, attribute = spec.strip().partition(":")
    if not colon or not module_name or not attribute:
        raise ScenarioError(f"env.factory={spec!r}: expected package.module:function")
    parts = module_name.split(".")
    module, error = None, None
    for i in range(
        len(parts), 0, -1
    ):  # package.module, or an attribute of one (gymnasium_robotics.mamujoco_v1)
        try:
            module = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError as exc:
            if exc.name is None or not module_name.startswith(exc.name):
                error = exc  # a module the factory's module imports is missing
                break
            error = error or exc
            continue
        except Exception as exc:  # whatever the module raises as it loads
            error = exc
            break
        rest, error = parts[i:], None
        break
    if module is None or error is not None:
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise ScenarioError(f"env.factory={spec!r}: cannot import {module_name!r}: {reason}") from None
    factory = module
    for part in [*rest, *attribute.split(".")]:
        factory = getattr(factory, part, None)
        if factory is None:
            raise ScenarioError(f"env.factory={spec!r}: {module_name!r} has no {attribute!r}")
    if not callable(factory):
        raise ScenarioError(f"env.factory={spec!r}: {attribute!r} is not callable")
    return factory


def _plain(value: Any) -> Any:
    """An OmegaConf container (or anything else) as plain Python values."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf
    except ImportError:  # pragma: no cover -- omegaconf is a dependency
        return value
    if isinstance(value, DictConfig | ListConfig):
        return OmegaConf.to_container(value, resolve=True)
    return value


def make_pettingzoo_vec_env(
    name: str,
    n_envs: int = 20,
    obs_mode: str = "local",
    agent_obsk: int = 1,
    seed: int = 0,
    max_episode_steps: int = 1000,
    action_map: str = "clip",
    env_config: Mapping[str, Any] | None = None,
) -> PettingZooVecEnv:
    """The family's factory (madpo.envs.make_vec_env's arguments, plus the run's env config group, which
    names env.factory and env.kwargs); agent_obsk means nothing here. `name`: pettingzoo, or a task that
    pettingzoo_task registered."""
    if family_of(name).factory not in (PETTINGZOO_FACTORY, make_pettingzoo_vec_env):
        raise ScenarioError(f"scenario {name!r} is not {SCENARIO!r} or a task pettingzoo_task registered")
    config = _plain(env_config) or {}
    factory = load_factory(config.get("factory"), name)
    kwargs = config.get("kwargs") or {}
    if not isinstance(kwargs, dict):
        raise ScenarioError(f"env.kwargs must be a mapping of keyword arguments, got {kwargs!r}")
    spec = str(config.get("factory")).strip()
    return PettingZooVecEnv(
        lambda: factory(**kwargs),
        n_envs=n_envs,
        obs_mode=obs_mode,
        seed=seed,
        max_episode_steps=max_episode_steps,
        action_map=action_map,
        label=spec,
        name=name,
    )


def _box(space: Any, what: str, label: str) -> Any:
    from gymnasium import spaces

    if not isinstance(space, spaces.Box):
        hint = " (MPE: continuous_actions=True)" if "action" in what else ""
        raise ScenarioError(f"{label}, {what} is {space}; env={SCENARIO} needs Box (continuous) spaces{hint}")
    return space


class PettingZooVecEnv:
    """`n_envs` copies of one PettingZoo ParallelEnv with the interface of madpo.envs.catalog.VecEnv.

    `make_env()` builds one copy. Attributes beyond VecEnv's: agent_names (the env's possible_agents),
    action_spaces, copy_seeds, envs (the copies), has_state (whether the state is the env's state()).
    """

    frame_skip = 1

    def __init__(
        self,
        make_env: Callable[[], Any],
        n_envs: int = 20,
        obs_mode: str = "local",
        seed: int = 0,
        max_episode_steps: int = 1000,
        action_map: str = "clip",
        label: str = SCENARIO,
        name: str = SCENARIO,
    ) -> None:
        self.name = name  # the scenario: pettingzoo, or a named task (pettingzoo_task)
        self.label = label
        self.n_envs = check_int("n_envs", n_envs, 1)
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {', '.join(OBS_MODES)}, got {obs_mode!r}")
        if action_map not in ACTION_MAPS:
            raise ValueError(f"action_map must be one of {', '.join(ACTION_MAPS)}, got {action_map!r}")
        self.obs_mode, self.action_map = obs_mode, action_map
        self.max_episode_steps = check_int("max_episode_steps", max_episode_steps, 1)
        self.envs: list[Any] = []
        try:
            for _ in range(self.n_envs):
                self.envs.append(self._build(make_env))
            self._read_spaces(self.envs[0])
        except BaseException:
            self.close()
            raise
        self.seed(check_int("seed", seed, 0))
        self._needs_reset = True
        self._pickle_restores: bool | None = None  # whether a pickle of the copies brings them back (unknown)

    # ---- construction -----------------------------------------------------------------------------------
    def _build(self, make_env: Callable[[], Any]) -> Any:
        try:
            env = make_env()
        except ScenarioError:
            raise
        except Exception as exc:
            raise ScenarioError(f"{self.label}: the factory failed: {_first_line(exc)}") from None
        if hasattr(env, "agent_iter"):
            raise ScenarioError(
                f"{self.label}: returned an AEC env; env={SCENARIO} needs a ParallelEnv (e.g. the module's "
                "parallel_env)"
            )
        missing = [a for a in ("reset", "step", "possible_agents", "action_space") if not hasattr(env, a)]
        if missing:
            raise ScenarioError(
                f"{self.label}: returned {type(env).__name__}, not a PettingZoo ParallelEnv (no "
                f"{', '.join(missing)})"
            )
        if not list(env.possible_agents):
            raise ScenarioError(f"{self.label}: the env has no agents (possible_agents is empty)")
        return env

    def _read_spaces(self, env: Any) -> None:
        self.agent_names = list(env.possible_agents)
        self.n_agents = len(self.agent_names)
        self.action_spaces = [
            _box(env.action_space(a), f"agent {a!r}: the action space", self.label) for a in self.agent_names
        ]
        obs_spaces = [
            _box(env.observation_space(a), f"agent {a!r}: the observation space", self.label)
            for a in self.agent_names
        ]
        self.act_dims = [int(np.prod(s.shape)) for s in self.action_spaces]
        self.act_low = [np.asarray(s.low, dtype=np.float32).reshape(-1) for s in self.action_spaces]
        self.act_high = [np.asarray(s.high, dtype=np.float32).reshape(-1) for s in self.action_spaces]
        if self.action_map == "affine":
            bad = [
                a
                for a, lo, hi in zip(self.agent_names, self.act_low, self.act_high, strict=True)
                if not (np.isfinite(lo).all() and np.isfinite(hi).all())
            ]
            if bad:
                raise ScenarioError(
                    f"{self.label}: train.action_map=affine needs finite action bounds, agent {bad[0]!r} "
                    "has infinite ones; use train.action_map=clip"
                )
        self._low64 = [lo.astype(np.float64) for lo in self.act_low]
        self._high64 = [hi.astype(np.float64) for hi in self.act_high]
        self._centre = [(hi + lo) / 2.0 for lo, hi in zip(self._low64, self._high64, strict=True)]
        self._half = [(hi - lo) / 2.0 for lo, hi in zip(self._low64, self._high64, strict=True)]
        self._act_dtypes = [s.dtype for s in self.action_spaces]
        self._act_shapes = [s.shape for s in self.action_spaces]
        self._local_dims = [int(np.prod(s.shape)) for s in obs_spaces]
        # The state: the env's state() when it has one, its size read after one reset (the first real
        # reset seeds the copy again).
        result = env.reset(seed=0)
        observations = result[0] if isinstance(result, tuple) else result
        try:
            self.state_dim = int(np.asarray(env.state()).size)
            self.has_state = True
        except (NotImplementedError, AttributeError):
            self.has_state = False
            self.state_dim = sum(self._local_dims)
        for k, agent in enumerate(self.agent_names):
            got = np.asarray(observations.get(agent, np.zeros(self._local_dims[k]))).size
            if got != self._local_dims[k]:
                raise ScenarioError(
                    f"{self.label}: agent {agent!r} observes {got} values, its observation space says "
                    f"{self._local_dims[k]}"
                )
        if self.obs_mode == "global":
            self.obs_dims = [self.state_dim + self.n_agents] * self.n_agents
        else:
            self.obs_dims = list(self._local_dims)
        self.default_order = list(range(self.n_agents))
        self.specialization_order = list(range(self.n_agents))
        n = self.n_envs
        self._local = [np.zeros((n, d), dtype=np.float32) for d in self._local_dims]
        self._state = np.zeros((n, self.state_dim), dtype=np.float32)
        self._steps = np.zeros(n, dtype=np.int64)
        self._episode_return = np.zeros(n)
        self._agent_id = np.eye(self.n_agents, dtype=np.float32)

    def seed(self, seed: int) -> None:
        """Copy i is reset with `copy_seeds[i]` (one SeedSequence(seed)) next time, then without a seed."""
        seed = check_int("seed", seed, 0)
        self.copy_seeds = [int(s) for s in np.random.SeedSequence(seed).generate_state(self.n_envs)]
        self._pending_seeds: list[int | None] = list(self.copy_seeds)

    # ---- observations -----------------------------------------------------------------------------------
    def _record(self, i: int, observations: Mapping[str, Any]) -> None:
        """Copy i's rows of the local observations and the state, from the env's latest output."""
        for k, agent in enumerate(self.agent_names):
            if agent in observations:
                self._local[k][i] = np.asarray(observations[agent], dtype=np.float32).reshape(-1)
        if self.has_state:
            env = self.envs[i]
            try:
                self._state[i] = np.asarray(env.state(), dtype=np.float32).reshape(-1)
            except Exception:
                if env.agents:
                    raise
                # Some envs have no state once the episode is over (a fallen multiwalker has no hull): the
                # final state keeps the last one; only a time limit bootstraps from it.
        else:
            self._state[i] = np.concatenate([local[i] for local in self._local])

    def _observe(self) -> tuple[list[np.ndarray], np.ndarray]:
        state = self._state.copy()
        if self.obs_mode == "local":
            return [local.copy() for local in self._local], state
        obs = np.empty((self.n_agents, self.n_envs, self.state_dim + self.n_agents), dtype=np.float32)
        obs[:, :, : self.state_dim] = state
        obs[:, :, self.state_dim :] = self._agent_id[:, None, :]
        return list(obs), state

    # ---- reset ------------------------------------------------------------------------------------------
    def _reset_copy(self, i: int) -> None:
        seed, self._pending_seeds[i] = self._pending_seeds[i], None
        result = self.envs[i].reset(seed=seed)
        observations = result[0] if isinstance(result, tuple) else result
        for local in self._local:
            local[i] = 0.0
        self._record(i, observations)
        self._steps[i] = 0
        self._episode_return[i] = 0.0

    def reset(self, seed: int | None = None) -> tuple[list[np.ndarray], np.ndarray]:
        """Start a new episode in every copy; returns (per-agent obs, state)."""
        if seed is not None:
            self.seed(seed)
        for i in range(self.n_envs):
            self._reset_copy(i)
        self._needs_reset = False
        return self._observe()

    # ---- step -------------------------------------------------------------------------------------------
    def _env_actions(self, actions: list[np.ndarray]) -> list[np.ndarray]:
        """Per agent, [n_envs, act_dim] in the env's dtype: checked, mapped, clipped to the box."""
        if len(actions) != self.n_agents:
            raise ValueError(f"{self.label}: expected actions for {self.n_agents} agents, got {len(actions)}")
        out = []
        for k, action in enumerate(actions):
            a = np.asarray(action, dtype=np.float64)
            if a.shape != (self.n_envs, self.act_dims[k]):
                raise ValueError(
                    f"{self.label}: agent {k}'s actions have shape {a.shape}, expected "
                    f"{(self.n_envs, self.act_dims[k])}"
                )
            if not np.isfinite(a).all():
                raise ValueError(f"{self.label}: actions contain NaN or infinite values")
            if self.action_map == "affine":
                a = self._centre[k] + self._half[k] * a
            a = np.minimum(np.maximum(a, self._low64[k]), self._high64[k])
            out.append(a.astype(self._act_dtypes[k], copy=False))
        return out

    def step(self, actions: list[np.ndarray]) -> VecStep:
        """Apply per-agent actions ([n_envs, act_dims[i]] each, mapped by `action_map`) to every copy."""
        if self._needs_reset:
            raise RuntimeError(f"{self.label}: call reset() before step()")
        env_actions = self._env_actions(actions)
        n = self.n_envs
        reward = np.zeros(n, dtype=np.float64)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        for i, env in enumerate(self.envs):
            live = set(env.agents)
            step_actions = {
                agent: env_actions[k][i].reshape(self._act_shapes[k])
                for k, agent in enumerate(self.agent_names)
                if agent in live
            }
            observations, rewards, terms, truncs, _ = env.step(step_actions)
            self._record(i, observations)
            values = [float(rewards[a]) for a in self.agent_names if a in rewards]
            if values:
                reward[i] = values[0] if all(v == values[0] for v in values) else float(np.mean(values))
            self._steps[i] += 1
            self._episode_return[i] += reward[i]
            if not env.agents:  # every agent has left: the episode is over
                terminated[i] = any(bool(terms.get(a, False)) for a in step_actions)
                truncated[i] = any(bool(truncs.get(a, False)) for a in step_actions)
                if not terminated[i]:
                    truncated[i] = True  # ended without a termination: a time limit
        truncated |= self._steps >= self.max_episode_steps
        obs, state = self._observe()
        reward32 = reward.astype(np.float32)
        done = terminated | truncated
        if not done.any():
            return VecStep(obs, state, reward32, terminated, truncated, obs, state, [])
        finished = np.flatnonzero(done)
        episodes = [(int(i), float(self._episode_return[i]), int(self._steps[i])) for i in finished]
        for i in finished:
            self._reset_copy(int(i))
        next_obs, next_state = self._observe()
        return VecStep(next_obs, next_state, reward32, terminated, truncated, obs, state, episodes)

    # ---- checkpoints ------------------------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """The copies (pickled, or None when they cannot be), counters and the current observations."""
        envs = None
        if self._pickle_restores is not False:  # once found not to, an env's pickle never will
            try:
                pickled = pickle.dumps(self.envs)
                self._pickle_restores = self._restores(pickle.loads(pickled))
            except Exception:
                self._pickle_restores = False
            if self._pickle_restores:
                envs = pickled
        return {
            "name": self.name,
            "n_envs": self.n_envs,
            "envs": envs,
            "local": [local.copy() for local in self._local],
            "state": self._state.copy(),
            "steps": self._steps.copy(),
            "episode_return": self._episode_return.copy(),
            "copy_seeds": list(self.copy_seeds),
            "pending_seeds": list(self._pending_seeds),
            "needs_reset": self._needs_reset,
        }

    def _restores(self, copies: list[Any]) -> bool:
        """Whether unpickled copies hold the state of the running ones. Many envs pickle by rebuilding
        themselves from their constructor's arguments (gymnasium's EzPickle: the Box2D and MuJoCo envs),
        which gives a fresh env that has not been reset: its agents (and its state) differ."""
        try:
            for running, copy in zip(self.envs, copies, strict=True):
                if list(copy.agents) != list(running.agents):
                    return False
                if self.has_state and not np.array_equal(
                    np.asarray(copy.state(), float), np.asarray(running.state(), float), equal_nan=True
                ):
                    return False
            return True
        finally:
            for copy in copies:
                with contextlib.suppress(Exception):
                    copy.close()

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore what get_state returned; ValueError (one line) when it cannot be."""
        if state.get("name") != self.name or state.get("n_envs") != self.n_envs:
            raise ValueError(
                f"saved env state is for {state.get('name')!r} x{state.get('n_envs')}, "
                f"not {self.name!r} x{self.n_envs}"
            )
        if state.get("envs") is None:
            raise ValueError(
                f"{self.label}: its copies did not survive pickling when the checkpoint was written (not "
                "picklable, or unpickled as fresh envs), so the run cannot resume; start it in a new run "
                "directory"
            )
        try:
            envs = pickle.loads(state["envs"])
        except Exception as exc:  # noqa: BLE001 -- a module gone, a damaged pickle: the same one line
            raise ValueError(
                f"{self.label}: its saved copies cannot be unpickled ({_first_line(exc)})"
            ) from None
        for env in self.envs:
            env.close()
        self.envs = envs
        for local, saved in zip(self._local, state["local"], strict=True):
            local[...] = saved
        self._state[...] = state["state"]
        self._steps[...] = state["steps"]
        self._episode_return[...] = state["episode_return"]
        self.copy_seeds = list(state["copy_seeds"])
        self._pending_seeds = list(state["pending_seeds"])
        self._needs_reset = bool(state["needs_reset"])

    def close(self) -> None:
        for env in self.envs:
            with contextlib.suppress(Exception):
                env.close()
        self.envs = []
        self._needs_reset = True


def _first_line(exc: Exception) -> str:
    """An exception as one line of an error message: its type and its message's first line."""
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0]}" if lines else type(exc).__name__
