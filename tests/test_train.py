"""The trainer: GAE with truncation bootstrapping, determinism, NaN detection, every algorithm runs."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch
from fake_vec_env import make_fake_vec_env
from test_happo import SPEC

import madpo.envs
from madpo import metrics as M
from madpo.algos import make_algorithm, registered
from madpo.algos.base import REGISTRY, Incentive
from madpo.algos.sequential import Sequential
from madpo.buffer import compute_gae
from madpo.config import compose_config
from madpo.nets import StackedActors, gaussian_log_prob, non_finite_actions
from madpo.observations import standardize_rows
from madpo.sink import TOPIC_EPISODE, TOPIC_EVAL, TOPIC_ITERATION, MemorySink
from madpo.train import TrainingError, build, train_run

TINY = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=400"]


@pytest.fixture
def fake_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)


def run(tmp_path: Path, overrides: list[str]) -> MemorySink:
    sink = MemorySink()
    train_run(compose_config(overrides), tmp_path, sink)
    return sink


def without_timing(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in M.TIMING_FIELDS} for r in records]


def test_gae_bootstraps_truncation_and_stops_at_termination() -> None:
    gamma, lam = 0.9, 0.8
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.5], [0.25], [1.0]])
    # step 0 truncated with V(final)=4, step 1 terminated, step 2 continues into V=2
    next_values = torch.tensor([[4.0], [0.0], [2.0]])
    dones = torch.tensor([[True], [True], [False]])
    adv, ret = compute_gae(rewards, values, next_values, dones, gamma, lam)
    d2 = 3.0 + gamma * 2.0 - 1.0
    d1 = 2.0 - 0.25
    d0 = 1.0 + gamma * 4.0 - 0.5
    assert torch.allclose(adv[:, 0], torch.tensor([d0, d1, d2]))
    assert torch.allclose(ret, adv + values)
    # without episode ends the advantage flows back
    adv2, _ = compute_gae(rewards, values, next_values, torch.zeros_like(dones), gamma, lam)
    assert adv2[1, 0] == pytest.approx(d1 + gamma * lam * d2)


@pytest.mark.parametrize("algo", registered())
def test_same_seed_same_metrics_bit_for_bit(algo: str, tmp_path: Path, fake_env: None) -> None:
    a = run(tmp_path / "a", [f"algo={algo}", *TINY])
    b = run(tmp_path / "b", [f"algo={algo}", *TINY])
    assert len(a.records[TOPIC_ITERATION]) == 4
    assert without_timing(a.records[TOPIC_ITERATION]) == without_timing(b.records[TOPIC_ITERATION])
    assert a.records[TOPIC_EPISODE] == b.records[TOPIC_EPISODE]
    c = run(tmp_path / "c", [f"algo={algo}", "seed=2", *TINY])
    assert without_timing(c.records[TOPIC_ITERATION]) != without_timing(a.records[TOPIC_ITERATION])


def test_records_carry_the_contract_fields(tmp_path: Path, fake_env: None) -> None:
    sink = run(tmp_path, ["algo=happo", *TINY])
    first = sink.records[TOPIC_ITERATION][0]
    for field in (
        M.ITERATION,
        M.ENV_STEPS,
        M.WALL_TIME,
        M.CPU_TIME,
        M.STEPS_PER_S,
        M.EPISODE_RETURN,
        M.EPISODE_LENGTH,
        M.LOSS_POLICY,
        M.LOSS_VALUE,
        M.ENTROPY,
        M.KL_OLD,
        M.GRAD_NORM_ACTOR,
        M.GRAD_NORM_CRITIC,
        M.LR_ACTOR,
        M.LR_CRITIC,
    ):
        assert field in first, field
    assert [r[M.ITERATION] for r in sink.records[TOPIC_ITERATION]] == [0, 1, 2, 3]
    assert [r[M.ENV_STEPS] for r in sink.records[TOPIC_ITERATION]] == [100, 200, 300, 400]
    episodes = sink.records[TOPIC_EPISODE]
    assert episodes and all(r[M.LENGTH] <= 30 for r in episodes)  # the fake env's time limit
    assert "yaml" in sink.metadata["config"] and "torch" in sink.metadata["versions"]


def test_nan_in_a_loss_names_iteration_and_agent_and_keeps_the_log(
    tmp_path: Path, fake_env: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    builds = {"n": 0}

    class NanTerm(Incentive):
        def __call__(self, batch_mean: torch.Tensor | None) -> torch.Tensor:
            return torch.tensor(float("nan"))

    def poisoned(self: Sequential, context: object, batch: object, agent: int, preceding: int | None):
        builds["n"] += 1
        # one term per agent per iteration: agent 2 of iteration 2 gets a nan term at its first step
        return NanTerm(self.actors[agent]) if builds["n"] > 6 and agent == 2 else None

    monkeypatch.setattr(Sequential, "incentive_for", poisoned)
    monkeypatch.setattr("madpo.algos.base.Algorithm.agent_order", lambda self: [0, 1, 2])
    sink = MemorySink()
    expected = (
        r"^iteration 2: loss/policy of agent 2 is nan; likely cause: too large a step "
        r"\(train.actor_lr=.+; lower it\)$"
    )
    with pytest.raises(TrainingError, match=expected):
        train_run(compose_config(["algo=happo", *TINY]), tmp_path, sink)
    assert [r[M.ITERATION] for r in sink.records[TOPIC_ITERATION]] == [0, 1]


def test_huge_learning_rate_stops_with_a_named_quantity(tmp_path: Path, fake_env: None) -> None:
    with pytest.raises(
        TrainingError,
        match=r"^iteration \d+: ((loss/\w+|grad_norm/\w+)( of agent \d)? is (nan|inf)|the actions of agent "
        r"\d are not finite: .*)(; likely cause: too large a step)? ?\(?train.actor_lr=1e\+30; lower it\)$",
    ):
        run(
            tmp_path,
            [
                "algo=mappo",
                "train.actor_lr=1e30",
                "train.critic_lr=1e30",
                *TINY[:-1],
                "budget.total_steps=4000",
            ],
        )


def test_a_huge_learning_rate_names_the_agent_whose_actions_went_non_finite_and_why(tmp_path: Path) -> None:
    """The plain preset's std = exp(log_std) has no bound: one step at lr 1e6 makes it inf. The run must say
    so before the environment sees the action, naming the iteration, not fail inside the env."""
    with pytest.raises(TrainingError) as info:
        run(tmp_path, ["algo=happo", "env=HalfCheetah-6x1", "preset=plain", "train.actor_lr=1e6", *TINY])
    assert re.fullmatch(
        r"iteration 1: the actions of agent \d are not finite: its std is inf, the last update grew its "
        r"log std to [0-9.e+]+ \(train.actor_lr=1e\+06; lower it\)",
        str(info.value),
    ), str(info.value)


@pytest.mark.parametrize("cause", ["observation", "parameters", "overflow"])
def test_non_finite_actions_are_traced_to_their_cause(cause: str) -> None:
    algo = make_algorithm(compose_config(["algo=happo", "train.hidden=[8,8]"]), SPEC, seed=3)
    obs = torch.zeros(SPEC.n_agents, 2, SPEC.obs_dim)
    actor = algo.actors[1]
    if cause == "observation":
        obs[1, 0, 0] = float("nan")
    elif cause == "parameters":
        with torch.no_grad():
            [w for w in actor.parameters() if w.dim() == 2][0][0, 0] = float("inf")
    else:
        with torch.no_grad():
            for p in actor.parameters():
                p.fill_(1e30)
        obs.fill_(1.0)
    with torch.no_grad():
        mean = torch.stack([a(obs[i]) for i, a in enumerate(algo.actors)])
        std = torch.stack([a.log_std.exp() for a in algo.actors]).unsqueeze(1)
    message = non_finite_actions(algo.actors, obs, mean, std, "train.actor_lr=0.1")
    assert message.startswith("the actions of agent 1 are not finite: ")
    expected = {
        "observation": "its observation is (the environment's state is not finite)",
        "parameters": "its network's parameters are nan or inf, so the last update diverged "
        "(train.actor_lr=0.1",
        "overflow": "its mean overflowed; the last update grew its parameters to |w| up to 1e+30",
    }[cause]
    assert expected in message


def test_a_configured_but_unregistered_algorithm_is_a_clear_error(
    tmp_path: Path, fake_env: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delitem(REGISTRY, "mappo")  # as if algo/mappo.yaml had no module yet
    with pytest.raises(TrainingError, match=r"^algorithm 'mappo' is not implemented; implemented: "):
        run(tmp_path, ["algo=mappo", *TINY])


@pytest.mark.slow
@pytest.mark.parametrize("env", ["HalfCheetah-6x1", "Ant-4x2"])
@pytest.mark.parametrize("algo", registered())
def test_every_algorithm_trains_two_iterations_on_mamujoco(algo: str, env: str, tmp_path: Path) -> None:
    overrides = [
        f"algo={algo}",
        f"env={env}",
        "train.n_envs=2",
        "train.rollout_steps=100",
        "budget.total_steps=400",
        "env.max_episode_steps=100",  # short evaluation episodes
    ]
    sink = run(tmp_path, overrides)
    records = sink.records[TOPIC_ITERATION]
    assert [r[M.ITERATION] for r in records] == [0, 1]
    assert [r[M.ITERATION] for r in sink.records[TOPIC_EVAL]] == [0, 1]  # the first and the last
    assert all(r[M.EVAL_RETURN] == r[M.EVAL_RETURN] for r in sink.records[TOPIC_EVAL])
    assert all(isinstance(r[M.LOSS_POLICY], float) and r[M.LOSS_POLICY] == r[M.LOSS_POLICY] for r in records)


def test_the_rollout_values_and_log_densities_equal_one_call_per_step() -> None:
    # the collector computes them once for the whole rollout; each must equal what a call at its own step
    # gives, the truncated copies' bootstrap values included (episodes of 7 steps end inside the rollout).
    # A product over all the rollout's rows may round differently from one over a step's 2 rows.
    cfg = compose_config(["algo=happo", "env=HalfCheetah-6x1", "env.max_episode_steps=7", *TINY[:3]])
    venv, algo, collector = build(cfg)
    results = []  # every step's result, in order
    step = venv.step

    def recording_step(actions):
        results.append(step(actions))
        return results[-1]

    try:
        venv.step = recording_step
        collector.set_current(*venv.reset())
        collector.collect(algo, 0)
    finally:
        venv.close()
    buf, policy = collector.buffer, StackedActors(algo.actors)
    with torch.no_grad():
        for t in range(buf.steps):
            close(buf.values[t], algo.critic(buf.state[t]))
            expected = gaussian_log_prob(buf.actions[:, t], policy.mean(buf.obs[:, t]), policy.log_std)
            assert torch.equal(buf.log_probs[:, t], expected)
        close(buf.last_values, algo.critic(collector.state))
        bootstrapped = torch.zeros_like(buf.truncation_values)
        truncated_steps = 0
        for t, result in enumerate(results):
            cut = np.flatnonzero(result.truncated & ~result.terminated)
            if cut.size:
                final = torch.from_numpy(standardize_rows(result.final_state[cut]).astype(np.float32))
                bootstrapped[t, torch.from_numpy(cut)] = algo.critic(final)
                truncated_steps += 1
        assert truncated_steps == buf.steps // 7
        close(buf.truncation_values, bootstrapped)
        assert bool((bootstrapped != 0).any())


def close(found: torch.Tensor, expected: torch.Tensor) -> None:
    torch.testing.assert_close(found, expected, rtol=1e-5, atol=1e-6)
