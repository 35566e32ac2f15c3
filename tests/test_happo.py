"""HAPPO's sequential update: agent m's advantage is scaled by the product of the preceding agents' ratios."""

from __future__ import annotations

import copy

import pytest
import torch

from madpo import metrics as M
from madpo.algos import make_algorithm
from madpo.config import compose_config
from madpo.data import Batch, EnvSpec

SPEC = EnvSpec(
    n_agents=3, obs_dim=4, act_dim=2, state_dim=5, default_order=[0, 1, 2], specialization_order=[2, 0, 1]
)


def random_batch(n: int = 64, seed: int = 0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(3, n, 4, generator=g)
    actions = torch.randn(3, n, 2, generator=g)
    return Batch(
        obs=obs,
        state=torch.randn(n, 5, generator=g),
        actions=actions,
        old_log_probs=-torch.rand(3, n, generator=g) - 1.0,
        old_means=torch.zeros(3, n, 2),
        old_log_std=torch.zeros(3, 2),
        advantages=torch.randn(n, generator=g),
        returns=torch.randn(n, generator=g),
        value_preds=torch.zeros(n),
    )


def make(algo: str, *overrides: str):
    cfg = compose_config([f"algo={algo}", "train.hidden=[8,8]", "train.actor_lr=0.01", *overrides])
    return make_algorithm(cfg, SPEC, seed=3)


def test_factor_is_the_product_of_the_preceding_agents_ratios(monkeypatch: pytest.MonkeyPatch) -> None:
    algo = make("happo")
    batch = random_batch()
    adv = algo.normalized_advantages(batch)
    seen: list[tuple[int, torch.Tensor, torch.Tensor]] = []
    original = algo.update_actor

    def spy(agent, obs, actions, old_log_probs, weights, *rest):
        expected = torch.ones_like(adv)
        with torch.no_grad():
            for earlier, _, _ in seen:  # agents already updated this iteration, with their new parameters
                new = algo.actors[earlier].log_prob(batch.obs[earlier], batch.actions[earlier])
                expected = expected * torch.exp(new - batch.old_log_probs[earlier])
        seen.append((agent, weights.clone(), expected))
        return original(agent, obs, actions, old_log_probs, weights, *rest)

    monkeypatch.setattr(algo, "update_actor", spy)
    algo.update(batch)
    assert sorted(a for a, _, _ in seen) == [0, 1, 2]
    assert torch.equal(seen[0][1], adv)  # the first agent: factor 1
    for _, weights, expected in seen[1:]:
        assert not torch.allclose(expected, torch.ones_like(expected))  # the preceding updates moved it
        torch.testing.assert_close(weights, expected * adv, rtol=1e-5, atol=1e-6)


def test_the_policy_step_hands_on_the_updated_policys_log_probs() -> None:
    # the factor of the next agent is built from them instead of a second forward pass: the same numbers
    algo = make("happo")
    batch = random_batch()
    step = algo.update_actor(1, batch.obs[1], batch.actions[1], batch.old_log_probs[1], batch.advantages)
    with torch.no_grad():
        assert torch.equal(step.log_probs, algo.actors[1].log_prob(batch.obs[1], batch.actions[1]))
    assert step.stats[M.KL_OLD] > 0


def test_random_order_is_fresh_each_iteration_and_fixed_orders_follow_the_env() -> None:
    algo = make("happo")
    orders = {tuple(algo.agent_order()) for _ in range(20)}
    assert len(orders) > 1 and all(sorted(o) == [0, 1, 2] for o in orders)
    assert make("happo", "algo.order=default").agent_order() == [0, 1, 2]
    assert make("happo", "algo.order=specialization").agent_order() == [2, 0, 1]


def test_checkpoint_state_restores_an_identical_update() -> None:
    a, b = make("happo"), make("happo")
    batch = random_batch()
    a.update(batch)
    b.load_state_dict(copy.deepcopy(a.state_dict()))  # as torch.save/load would: no shared tensors
    assert a.update(batch) == b.update(batch)


def test_mappo_shares_one_actor() -> None:
    algo = make("mappo")
    assert algo.actors[0] is algo.actors[1] is algo.actors[2]
    before = [p.clone() for p in algo.actors[0].parameters()]
    algo.update(random_batch())
    assert any(not torch.equal(p, q) for p, q in zip(before, algo.actors[0].parameters(), strict=True))
    assert len(algo.state_dict()["actors"]) == 1


def test_the_multi_tensor_adam_takes_the_default_adams_steps_bit_for_bit() -> None:
    # every network's optimiser is PyTorch's foreach Adam: the default per-tensor path's update exactly
    from madpo.algos.base import adam
    from madpo.nets import GaussianActor

    torch.manual_seed(0)
    actor = GaussianActor(23, 1, [64, 64], 0.5, 0.01, layer_norm=True, std_mode="sigmoid")
    twin, before = copy.deepcopy(actor), copy.deepcopy(actor)
    foreach = adam(actor, 5e-4, 1e-5)
    default = torch.optim.Adam(twin.parameters(), lr=5e-4, eps=1e-5, foreach=False)
    assert foreach.param_groups[0]["foreach"]
    g = torch.Generator().manual_seed(1)
    for _ in range(20):
        for p, q in zip(actor.parameters(), twin.parameters(), strict=True):
            p.grad = torch.randn(p.shape, generator=g)
            q.grad = p.grad.clone()
        foreach.step()
        default.step()
    assert all(torch.equal(p, q) for p, q in zip(actor.parameters(), twin.parameters(), strict=True))
    steps = [(p - q).abs().max().item() for p, q in zip(actor.parameters(), before.parameters(), strict=True)]
    assert min(steps) > 1e-4  # every parameter moved: the comparison above is not of two idle optimisers
