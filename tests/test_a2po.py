"""A2PO: preceding-agent off-policy correction, the clipped objective's inputs, semi-greedy order, runs."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from test_happo import SPEC, random_batch

from madpo import metrics as M
from madpo.algos import make_algorithm
from madpo.algos.a2po import adaptive_clip, order_scores, preopc_advantages, semi_greedy_order
from madpo.algos.base import Algorithm
from madpo.buffer import compute_gae
from madpo.config import ConfigError, compose_config
from madpo.sink import TOPIC_ITERATION, MemorySink
from madpo.train import train_run

TINY_REAL = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=200"]
GAMMA, LAM = 0.9, 0.8


def make(*overrides: str):
    cfg = compose_config(
        [
            "algo=a2po",
            "train.hidden=[8,8]",
            "train.actor_lr=0.01",
            f"train.gamma={GAMMA}",
            f"train.gae_lambda={LAM}",
            *overrides,
        ]
    )
    return make_algorithm(cfg, SPEC, seed=3)


def test_preopc_on_hand_numbers() -> None:
    # one env, three steps, TD errors 1, 2, 3; trace c_1 = 0.5, c_2 = 2 (the caller truncates; here unclipped)
    deltas = torch.tensor([[1.0], [2.0], [3.0]])
    no_ends = torch.zeros(3, 1, dtype=torch.bool)
    gae, _ = compute_gae(deltas, torch.zeros(3, 1), torch.zeros(3, 1), no_ends, 1.0, 0.5)
    trace = torch.tensor([[7.0], [0.5], [2.0]])  # c_0 never enters: nothing precedes step 0
    corrected = preopc_advantages(gae, no_ends, trace, 1.0, 0.5)
    a2 = 3.0
    a1 = 2.0 + 0.5 * 2.0 * a2
    a0 = 1.0 + 0.5 * 0.5 * a1
    torch.testing.assert_close(corrected[:, 0], torch.tensor([a0, a1, a2]))
    # an episode end after step 0 cuts the trace there
    ends = torch.tensor([[True], [False], [False]])
    gae_cut, _ = compute_gae(deltas, torch.zeros(3, 1), torch.zeros(3, 1), ends, 1.0, 0.5)
    torch.testing.assert_close(
        preopc_advantages(gae_cut, ends, trace, 1.0, 0.5)[:, 0], torch.tensor([1.0, a1, a2])
    )
    # with c = 1 it is GAE
    torch.testing.assert_close(preopc_advantages(gae, no_ends, torch.ones(3, 1), 1.0, 0.5), gae)


def trajectory_batch(algo: Algorithm, steps: int = 16, n_envs: int = 4, seed: int = 0):
    """A batch whose advantages are GAE of known TD errors, with log-probs of the current actors."""
    g = torch.Generator().manual_seed(seed)
    batch = random_batch(steps * n_envs, seed)
    rewards = torch.randn(steps, n_envs, generator=g)
    values = torch.randn(steps, n_envs, generator=g)
    next_values = torch.randn(steps, n_envs, generator=g)
    dones = torch.rand(steps, n_envs, generator=g) < 0.15
    advantages, returns = compute_gae(rewards, values, next_values, dones, GAMMA, LAM)
    with torch.no_grad():
        old = torch.stack([a.log_prob(batch.obs[i], batch.actions[i]) for i, a in enumerate(algo.actors)])
    batch = batch._replace(
        old_log_probs=old, advantages=advantages.reshape(-1), returns=returns.reshape(-1), dones=dones
    )
    return batch, rewards + GAMMA * next_values - values


def hand_corrected(deltas: torch.Tensor, dones: torch.Tensor, trace: torch.Tensor) -> torch.Tensor:
    """A_t = sum_l (gamma lam)^l prod_{j=1..l} c_{t+j} delta_{t+l}, summed only within the episode."""
    steps, n_envs = deltas.shape
    out = torch.zeros(steps, n_envs, dtype=torch.float64)
    for e in range(n_envs):
        for t in range(steps):
            weight, total = 1.0, 0.0
            for u in range(t, steps):
                if u > t:
                    weight *= GAMMA * LAM * float(trace[u, e])
                total += weight * float(deltas[u, e])
                if dones[u, e]:
                    break
            out[t, e] = total
    return out


def test_correction_on_three_agents_equals_the_hand_computed_value(monkeypatch: pytest.MonkeyPatch) -> None:
    algo = make("algo.order=default")
    batch, deltas = trajectory_batch(algo)
    steps, n_envs = batch.dones.shape
    seen: list[tuple[int, torch.Tensor, torch.Tensor, float]] = []
    original = algo.update_actor

    def spy(agent, obs, actions, old_log_probs, weights, ratio_scale=None, clip=None, extra=None):
        seen.append((agent, weights.clone(), ratio_scale.clone(), clip))
        return original(agent, obs, actions, old_log_probs, weights, ratio_scale, clip, extra)

    monkeypatch.setattr(algo, "update_actor", spy)
    # the agents' ratios after their own updates, recorded as each one finishes
    ratios: dict[int, torch.Tensor] = {}
    update_critic = algo.update_critic

    def record_all(b):
        with torch.no_grad():
            for i, a in enumerate(algo.actors):
                ratios[i] = torch.exp(a.log_prob(b.obs[i], b.actions[i]) - b.old_log_probs[i])
        return update_critic(b)

    monkeypatch.setattr(algo, "update_critic", record_all)
    algo.update(batch)
    assert [a for a, *_ in seen] == [0, 1, 2]
    eps, eps_pre = 0.2, 0.1  # HalfCheetah-6x1 clip and half of it
    for position, (_, weights, scale, clip) in enumerate(seen):
        preceding = torch.ones(steps * n_envs)
        for earlier, *_ in seen[:position]:
            preceding = preceding * ratios[earlier]
        trace = preceding.clamp(max=1.0).reshape(steps, n_envs)
        expected = hand_corrected(deltas, batch.dones, trace).reshape(-1).float()
        expected = (expected - expected.mean()) / (expected.std() + 1e-5)
        torch.testing.assert_close(weights, expected, rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(scale, preceding.clamp(1 - eps_pre, 1 + eps_pre))
        assert clip == pytest.approx(eps * (0.5 + 0.5 * (position + 1) / 3))
    assert not torch.allclose(seen[2][2], torch.ones_like(seen[2][2]))  # the predecessors really moved


def test_adaptive_clip_grows_with_the_position() -> None:
    assert adaptive_clip(0.2, 1, 4, 0.5) == pytest.approx(0.125)
    assert adaptive_clip(0.2, 4, 4, 0.5) == pytest.approx(0.2)
    assert adaptive_clip(0.2, 2, 4, 0.0) == pytest.approx(0.2)


def test_order_scores_are_mean_absolute_advantage_over_value() -> None:
    advantages = torch.tensor([[1.0, -1.0], [4.0, 0.0], [-2.0, 2.0]])
    values = torch.tensor([2.0, -0.5])
    torch.testing.assert_close(order_scores(advantages, values), torch.tensor([1.25, 1.0, 2.5]))


def test_semi_greedy_alternates_the_best_remaining_agent_and_a_random_one() -> None:
    scores = np.array([0.1, 0.9, 0.5, 0.7, 0.3])
    random_picks = set()
    for seed in range(40):
        order = semi_greedy_order(scores, np.random.default_rng(seed))
        assert sorted(order) == [0, 1, 2, 3, 4]
        assert order[0] == 1  # the highest score
        for position in (2, 4):  # greedy positions: the best of what is left
            left = order[position:]
            assert order[position] == max(left, key=lambda i: scores[i])
        random_picks.add(order[1])
    assert random_picks == {0, 2, 3, 4}  # the random position reaches every remaining agent


def test_tied_scores_favour_no_agent() -> None:
    firsts = {semi_greedy_order(np.ones(4), np.random.default_rng(seed))[0] for seed in range(40)}
    assert firsts == {0, 1, 2, 3}


def test_orders_follow_the_config() -> None:
    batch, _ = trajectory_batch(make())
    assert make("algo.order=default").update_order(batch) == [0, 1, 2]
    assert make("algo.order=specialization").update_order(batch) == [2, 0, 1]
    semi = make()
    assert sorted(semi.update_order(batch)) == [0, 1, 2]
    with pytest.raises(ConfigError, match="algo.order='greedy': must be one of"):
        compose_config(["algo=a2po", "algo.order=greedy"])


def test_checkpoint_state_restores_an_identical_update() -> None:
    a, b = make(), make()
    batch, _ = trajectory_batch(a)
    a.update(batch)
    b.load_state_dict(copy.deepcopy(a.state_dict()))
    assert a.update(batch) == b.update(batch)


def test_a_batch_without_episode_ends_is_refused() -> None:
    with pytest.raises(ValueError, match="batch.dones"):
        make().update(random_batch())


@pytest.mark.parametrize("env", ["HalfCheetah-6x1", "Ant-4x2"])
def test_two_iterations_on_mamujoco_are_deterministic(env: str, tmp_path: Path) -> None:
    runs = []
    for name in ("a", "b"):
        sink = MemorySink()
        train_run(compose_config(["algo=a2po", f"env={env}", *TINY_REAL]), tmp_path / name, sink)
        runs.append(
            [{k: v for k, v in r.items() if k not in M.TIMING_FIELDS} for r in sink.records[TOPIC_ITERATION]]
        )
    assert len(runs[0]) == 2
    assert runs[0] == runs[1]
    assert all(math.isfinite(r[M.LOSS_POLICY]) for r in runs[0])
