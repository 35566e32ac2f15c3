"""env=pettingzoo: any PettingZoo ParallelEnv with Box actions through madpo/envs/pettingzoo.py.

MaMuJoCo HalfCheetah-6x1 through the adapter equals the native vector env step for step: both built from
the same seed, with train.action_map=clip (the adapter clips to the env's boxes, as the native clip map
does; the native affine map charges its control cost on the unclipped control, which a ParallelEnv, given
actions inside its spaces, never sees). Like is compared with like: the adapter's env.obs_mode=local is
the env's own observation, which is the native local mode at the same agent_obsk; its global mode is
state() plus a one-hot id, as the native global mode. The native env has no observation standardisation
of its own (that is train.obs_standardize, in the trainer, for every scenario alike).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from madpo.config import compose_config
from madpo.envs import ScenarioError, make_vec_env
from madpo.sink import TOPIC_EPISODE, TOPIC_ITERATION, MemorySink

N_ENVS = 2
TIME_LIMIT = 40
GYMNASIUM_ROBOTICS = {
    "factory": "gymnasium_robotics.mamujoco_v1:parallel_env",
    "kwargs": {"scenario": "HalfCheetah", "agent_conf": "6x1", "agent_obsk": 1},
}
# gymnasium-robotics' env built as the native scenario's reference is (its own time limit, which the
# adapter reports as the env's truncation)
REFERENCE = {
    "factory": "madpo.envs.scenarios:reference_env",
    "kwargs": {"name": "HalfCheetah-6x1", "agent_obsk": 1, "max_episode_steps": TIME_LIMIT},
}


def _same(actual: list[np.ndarray], expected: list[np.ndarray]) -> bool:
    return len(actual) == len(expected) and all(
        np.array_equal(a, e) for a, e in zip(actual, expected, strict=True)
    )


@pytest.mark.parametrize("factory", [GYMNASIUM_ROBOTICS, REFERENCE], ids=["parallel_env", "reference_env"])
@pytest.mark.parametrize("obs_mode", ["local", "global"])
def test_mamujoco_through_the_adapter_equals_the_native_scenario(factory: dict, obs_mode: str) -> None:
    native = make_vec_env("HalfCheetah-6x1", N_ENVS, obs_mode, seed=5, max_episode_steps=TIME_LIMIT)
    adapted = make_vec_env(
        "pettingzoo", N_ENVS, obs_mode, seed=5, max_episode_steps=TIME_LIMIT, env_config=factory
    )
    try:
        for key in ("n_agents", "obs_dims", "act_dims", "state_dim"):
            assert getattr(adapted, key) == getattr(native, key), key
        assert adapted.has_state and adapted.copy_seeds == native.copy_seeds
        for mine, theirs in zip(
            adapted.act_low + adapted.act_high, native.act_low + native.act_high, strict=True
        ):
            assert np.array_equal(mine, theirs)
        (obs_a, state_a), (obs_n, state_n) = adapted.reset(), native.reset()
        assert _same(obs_a, obs_n) and np.array_equal(state_a, state_n)
        rng = np.random.default_rng(0)
        episodes = 0
        for t in range(3 * TIME_LIMIT + 7):
            # up to twice the bounds: clipping is exercised
            actions = [rng.uniform(-2, 2, (N_ENVS, d)).astype(np.float32) for d in native.act_dims]
            a, n = adapted.step(actions), native.step(actions)
            for field in ("reward", "terminated", "truncated", "state", "final_state"):
                assert np.array_equal(getattr(a, field), getattr(n, field)), f"step {t}: {field}"
            assert _same(a.obs, n.obs) and _same(a.final_obs, n.final_obs), f"step {t}: observations"
            assert a.episodes == n.episodes, f"step {t}: finished episodes"
            episodes += len(a.episodes)
        assert episodes == 3 * N_ENVS  # every copy crossed the time limit three times, as truncations
    finally:
        adapted.close()
        native.close()


def _multiwalker(tmp_path: Path, *more: str, on_progress=None) -> tuple:
    from madpo.train import train_run

    cfg = _multiwalker_config(*more)
    sink = MemorySink()
    summary = train_run(cfg, tmp_path, sink, on_progress=on_progress)
    return cfg, sink, summary


def _multiwalker_config(*more: str):
    pytest.importorskip("Box2D", reason="PettingZoo's SISL envs need pettingzoo[sisl]")
    return compose_config(
        [
            "algo=happo",
            "env=pettingzoo",
            "env.factory=pettingzoo.sisl.multiwalker_v10:parallel_env",
            "env.kwargs={n_walkers: 2, max_cycles: 60}",
            "budget=smoke",
            "budget.total_steps=1200",
            "train.n_envs=3",
            "train.rollout_steps=100",
            "eval.episodes=1",
            *more,
        ]
    )


def test_multiwalker_trains_for_a_smoke_budget(tmp_path: Path) -> None:
    """A PettingZoo env with continuous actions of its own (SISL multiwalker: Box2D walkers carrying a
    package; 2 agents, 4 actions in [-1, 1] each, 31 observations, a state() of its own)."""
    cfg, sink, summary = _multiwalker(tmp_path)
    iterations = sink.records[TOPIC_ITERATION]
    assert summary["env_steps"] == 1200 and len(iterations) == 4
    assert all(np.isfinite(r["actor_loss"]) for r in iterations if "actor_loss" in r)
    # walkers fall (terminations) or reach max_cycles=60 (truncations) well within 400 steps a copy
    assert sink.records[TOPIC_EPISODE]
    assert (tmp_path / "checkpoint.pt").exists()
    assert cfg.env.kwargs.n_walkers == 2
    # a finished run steps no env again: run again, it returns its summary
    from madpo.train import train_run

    assert train_run(cfg, tmp_path, MemorySink())["env_steps"] == 1200


def test_a_stopped_run_whose_env_does_not_survive_pickling_is_refused_in_one_line(tmp_path: Path) -> None:
    """multiwalker pickles by rebuilding itself unreset (gymnasium's EzPickle), so its checkpoint cannot
    bring the copies back: resuming a run stopped part-way is one line naming the checkpoint, not a
    crash at the next step."""
    from madpo.train import TrainingError, train_run

    def stop_after_two(info: dict) -> None:
        if info["env_steps"] >= 600:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _multiwalker(tmp_path, on_progress=stop_after_two)
    cfg = _multiwalker_config()
    with pytest.raises(TrainingError, match="did not survive pickling") as info:
        train_run(cfg, tmp_path, MemorySink())
    assert str(tmp_path / "checkpoint.pt") in str(info.value) and "\n" not in str(info.value)


def test_multiwalker_episodes_end_by_termination_and_by_time_limit() -> None:
    pytest.importorskip("Box2D", reason="PettingZoo's SISL envs need pettingzoo[sisl]")
    config = {
        "factory": "pettingzoo.sisl.multiwalker_v10:parallel_env",
        "kwargs": {"n_walkers": 2, "max_cycles": 30},
    }
    venv = make_vec_env("pettingzoo", 4, "local", seed=2, env_config=config)
    try:
        assert (venv.n_agents, venv.act_dims, venv.obs_dims) == (2, [4, 4], [31, 31])
        venv.reset()
        rng = np.random.default_rng(1)
        terminated = truncated = 0
        for _ in range(120):
            scale = np.array([[1.0], [1.0], [0.0], [0.0]], dtype=np.float32)  # two copies stand still
            actions = [rng.uniform(-1, 1, (4, 4)).astype(np.float32) * scale for _ in range(2)]
            step = venv.step(actions)
            terminated += int((step.terminated & ~step.truncated).sum())
            truncated += int((step.truncated & ~step.terminated).sum())
        assert truncated >= 2 and terminated + truncated >= 4
    finally:
        venv.close()


def test_an_own_time_limit_is_a_truncation() -> None:
    venv = make_vec_env("pettingzoo", 1, "local", seed=0, max_episode_steps=5, env_config=GYMNASIUM_ROBOTICS)
    try:
        venv.reset()
        steps = [venv.step([np.zeros((1, 1), np.float32)] * 6) for _ in range(5)]
        assert [bool(s.truncated[0]) for s in steps] == [False] * 4 + [True]
        assert not any(s.terminated[0] for s in steps) and steps[-1].episodes[0][2] == 5
    finally:
        venv.close()


class _NoState:
    """A ParallelEnv without state() (PettingZoo's base raises NotImplementedError) and shared rewards."""

    metadata: dict = {}

    def __init__(self, agents: int = 2, discrete: bool = False) -> None:
        from gymnasium import spaces

        self.possible_agents = [f"a{i}" for i in range(agents)]
        self.agents: list[str] = []
        self._act = spaces.Discrete(3) if discrete else spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self._obs = spaces.Box(-np.inf, np.inf, (3,), dtype=np.float32)
        self.t = 0

    def action_space(self, agent: str):
        return self._act

    def observation_space(self, agent: str):
        return self._obs

    def state(self):
        raise NotImplementedError

    def close(self) -> None:
        pass

    def reset(self, seed=None, options=None):
        self.agents, self.t = list(self.possible_agents), 0
        return {a: np.full(3, i, np.float32) for i, a in enumerate(self.agents)}, {}

    def step(self, actions):
        self.t += 1
        obs = {a: np.full(3, self.t + i, np.float32) for i, a in enumerate(self.agents)}
        rewards = {a: float(np.sum(actions[a])) for a in self.agents}
        done = self.t >= 3
        terms = dict.fromkeys(self.agents, done)
        truncs = dict.fromkeys(self.agents, False)
        if done:
            self.agents = []
        return obs, rewards, terms, truncs, {a: {} for a in obs}


def no_state_env(**kwargs):
    return _NoState(**kwargs)


FAKE = f"{__name__}:no_state_env"


def test_without_state_the_state_is_the_observations_joined_and_rewards_averaged() -> None:
    venv = make_vec_env("pettingzoo", 2, "local", env_config={"factory": FAKE, "kwargs": {}})
    try:
        assert not venv.has_state and venv.state_dim == 6
        _, state = venv.reset()
        assert state.tolist() == [[0, 0, 0, 1, 1, 1]] * 2
        actions = [np.full((2, 2), 0.25, np.float32), np.full((2, 2), 0.75, np.float32)]
        step = venv.step(actions)
        assert step.state.tolist() == [[1, 1, 1, 2, 2, 2]] * 2
        assert step.reward.tolist() == [1.0, 1.0]  # the mean of 0.5 and 1.5
        venv.step(actions)
        last = venv.step(actions)
        assert last.terminated.all() and not last.truncated.any() and len(last.episodes) == 2
        assert last.state.tolist() == [[0, 0, 0, 1, 1, 1]] * 2  # the next episode's
    finally:
        venv.close()


def test_a_checkpoint_brings_back_copies_whose_pickle_holds_their_state() -> None:
    """A plain env pickles as it is: restored into another vector env, it steps on from where it was.
    gymnasium-robotics' MaMuJoCo unpickles as a fresh env (EzPickle), so its state is not kept."""
    config = {"factory": FAKE, "kwargs": {}}
    running, restored = (make_vec_env("pettingzoo", 2, "local", env_config=config) for _ in range(2))
    actions = [np.full((2, 2), 0.25, np.float32), np.full((2, 2), 0.75, np.float32)]
    try:
        running.reset()
        running.step(actions)
        restored.set_state(running.get_state())
        assert restored.step(actions).state.tolist() == running.step(actions).state.tolist()
        assert running.step(actions).terminated.all()  # the third step of the saved episodes
    finally:
        running.close()
        restored.close()
    # a damaged pickle (here: one whose class is gone) is one line, and the running copies are kept
    venv = make_vec_env("pettingzoo", 2, "local", env_config=config)
    try:
        venv.reset()
        running_state = venv.get_state()
        damaged = {**running_state, "envs": running_state["envs"].replace(b"_NoState", b"_Missing")}
        with pytest.raises(ValueError, match="cannot be unpickled \\(AttributeError: ") as info:
            venv.set_state(damaged)
        assert "\n" not in str(info.value) and venv.step(actions).state.tolist() == [[1, 1, 1, 2, 2, 2]] * 2
    finally:
        venv.close()
    mamujoco = make_vec_env("pettingzoo", 1, "local", env_config=GYMNASIUM_ROBOTICS)
    try:
        mamujoco.reset()
        mamujoco.step([np.zeros((1, 1), np.float32)] * 6)
        saved = mamujoco.get_state()
        assert saved["envs"] is None
        with pytest.raises(ValueError, match="did not survive pickling"):
            mamujoco.set_state(saved)
    finally:
        mamujoco.close()


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"factory": FAKE, "kwargs": {"discrete": True}}, "needs Box (continuous) spaces"),
        ({"factory": "no_such_package.envs:parallel_env"}, "cannot import 'no_such_package.envs'"),
        ({"factory": "numpy:no_such_function"}, "has no 'no_such_function'"),
        ({"factory": "numpy"}, "expected package.module:function"),
        ({"factory": None}, "needs env.factory=package.module:function"),
        ({"factory": FAKE, "kwargs": {"agents": 0}}, "the env has no agents"),
        ({"factory": FAKE, "kwargs": {"colour": 1}}, "the factory failed: TypeError"),
    ],
)
def test_bad_input_is_one_line(config: dict, message: str) -> None:
    with pytest.raises(ScenarioError, match=re.escape(message)) as info:
        make_vec_env("pettingzoo", 1, env_config=config)
    assert "\n" not in str(info.value)


def test_madpo_train_says_a_bad_factory_in_one_line(tmp_path: Path) -> None:
    from madpo.train import TrainingError, train_run

    cfg = compose_config(["env=pettingzoo", "env.factory=no_such_package:make", "budget=smoke"])
    with pytest.raises(TrainingError, match="cannot import 'no_such_package'") as info:
        train_run(cfg, tmp_path, MemorySink())
    assert "\n" not in str(info.value)
