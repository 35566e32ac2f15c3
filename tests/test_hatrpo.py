"""HATRPO: conjugate gradient, the KL-constrained step with its line search, and short real-env runs."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from test_happo import SPEC, random_batch

from madpo import metrics as M
from madpo.algos import make_algorithm
from madpo.algos.base import NonFiniteLoss
from madpo.algos.hatrpo import TRUST_ACCEPTED, TRUST_KL, conjugate_gradient, fisher_vector_product
from madpo.config import ConfigError, compose_config
from madpo.divergence import gaussian_kl
from madpo.nets import GaussianActor, MeanTangents
from madpo.sink import TOPIC_ITERATION, MemorySink
from madpo.train import train_run

TINY_REAL = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=200"]


def make(*overrides: str):
    cfg = compose_config(["algo=hatrpo", "train.hidden=[8,8]", *overrides])
    return make_algorithm(cfg, SPEC, seed=3)


def test_conjugate_gradient_solves_a_known_spd_system() -> None:
    g = torch.Generator().manual_seed(0)
    q = torch.randn(6, 6, generator=g, dtype=torch.float64)
    a = q @ q.T + 0.5 * torch.eye(6, dtype=torch.float64)
    b = torch.randn(6, generator=g, dtype=torch.float64)
    calls = []

    def matvec(v: torch.Tensor) -> torch.Tensor:
        calls.append(1)
        return a @ v

    x = conjugate_gradient(matvec, b, iters=6)
    torch.testing.assert_close(x, torch.linalg.solve(a, b), rtol=1e-8, atol=1e-8)
    assert len(calls) == 6  # n steps for an n x n system, only matrix-vector products
    assert torch.equal(
        conjugate_gradient(matvec, torch.zeros(6, dtype=torch.float64), iters=6), torch.zeros(6)
    )


def random_actor(layer_norm: bool, std_mode: str, seed: int) -> GaussianActor:
    """A float64 actor whose LayerNorms have random weights and biases (not the identity they start as)."""
    torch.manual_seed(seed)
    actor = GaussianActor(7, 3, [16, 8], 0.5, 0.5, layer_norm=layer_norm, std_mode=std_mode).double()
    with torch.no_grad():
        for module in actor.mean_net:
            if isinstance(module, torch.nn.LayerNorm):
                module.weight.normal_()
                module.bias.normal_()
        actor.std_param.uniform_(-1.0, 1.0)
    return actor


@pytest.mark.parametrize("layer_norm", [False, True])
def test_mean_tangents_equal_forward_mode_autodiff(layer_norm: bool) -> None:
    actor = random_actor(layer_norm, "exp", seed=1)
    net = actor.mean_net
    obs = torch.randn(50, 7, dtype=torch.float64)
    params = tuple(p.detach() for p in net.parameters())
    tangents = tuple(torch.randn_like(p) for p in params)
    names = [name for name, _ in net.named_parameters()]

    def mean_of(*weights: torch.Tensor) -> torch.Tensor:
        return torch.func.functional_call(net, dict(zip(names, weights, strict=True)), (obs,))

    _, expected = torch.func.jvp(mean_of, params, tangents)
    torch.testing.assert_close(MeanTangents(net, obs)(tangents), expected, rtol=1e-10, atol=1e-12)


def test_mean_tangents_name_a_layer_they_cannot_push_through() -> None:
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Tanh(), torch.nn.Linear(4, 2))
    with pytest.raises(TypeError, match="Tanh has no hand-written"):
        MeanTangents(net, torch.randn(5, 3))


@pytest.mark.parametrize("layer_norm", [False, True])
@pytest.mark.parametrize("std_mode", ["exp", "sigmoid"])
def test_fisher_vector_product_is_the_hessian_of_the_mean_kl(layer_norm: bool, std_mode: str) -> None:
    """The Gauss-Newton product J^T H J v equals HARL's grad (grad KL . v) at theta_old, plus damping."""
    actor = random_actor(layer_norm, std_mode, seed=2)
    obs = torch.randn(40, 7, dtype=torch.float64)
    params = [*actor.mean_net.parameters(), actor.std_param]
    with torch.no_grad():
        old_mean, old_log_std = actor(obs), actor.log_std.clone()
    kl = gaussian_kl(old_mean, old_log_std, actor(obs), actor.log_std).mean()
    kl_grad = torch.cat([g.reshape(-1) for g in torch.autograd.grad(kl, params, create_graph=True)])
    product = fisher_vector_product(actor, obs, actor(obs), damping=0.1)
    for _ in range(3):  # the products reuse one graph and one trace
        v = torch.randn(kl_grad.numel(), dtype=torch.float64)
        hessian_v = torch.autograd.grad(kl_grad @ v, params, retain_graph=True)
        expected = torch.cat([h.reshape(-1) for h in hessian_v]) + 0.1 * v
        torch.testing.assert_close(product(v), expected, rtol=1e-9, atol=1e-11)


def on_policy_agent_batch(algo, agent: int = 0, n: int = 256):
    """Agent `agent`'s batch with log-probs of its current actor (ratio 1 before the step)."""
    batch = random_batch(n)
    obs, actions = batch.obs[agent], batch.actions[agent]
    with torch.no_grad():
        old_log_probs = algo.actors[agent].log_prob(obs, actions)
    return obs, actions, old_log_probs, algo.normalized_advantages(batch)


def surrogate(actor, obs, actions, old_log_probs, weights) -> float:
    with torch.no_grad():
        return float((torch.exp(actor.log_prob(obs, actions) - old_log_probs) * weights).mean())


@pytest.mark.parametrize("delta", [0.001, 0.01, 0.05])
def test_step_respects_the_kl_threshold_and_improves_the_surrogate(delta: float) -> None:
    algo = make(f"algo.kl_threshold={delta}")
    actor = algo.actors[0]
    obs, actions, old_log_probs, weights = on_policy_agent_batch(algo)
    with torch.no_grad():
        old_mean, old_log_std = actor(obs), actor.log_std.clone()
    before = surrogate(actor, obs, actions, old_log_probs, weights)
    stats, log_probs = algo.update_actor(0, obs, actions, old_log_probs, weights)
    with torch.no_grad():  # the step hands on the updated policy's log-probs: the same forward pass
        assert torch.equal(log_probs, actor.log_prob(obs, actions))
    with torch.no_grad():
        kl = float(gaussian_kl(old_mean, old_log_std, actor(obs), actor.log_std).mean())
    assert stats[TRUST_ACCEPTED] == 1.0
    assert 0.05 * delta < kl <= delta * (1 + 1e-4)  # a real step, inside the trust region
    assert stats[TRUST_KL] == pytest.approx(kl, rel=1e-4)
    assert surrogate(actor, obs, actions, old_log_probs, weights) > before
    assert stats[M.LOSS_POLICY] == pytest.approx(-surrogate(actor, obs, actions, old_log_probs, weights))


def test_no_improving_step_keeps_the_old_parameters() -> None:
    algo = make()
    actor = algo.actors[1]
    obs, actions, old_log_probs, _ = on_policy_agent_batch(algo, agent=1)
    before = [p.clone() for p in actor.parameters()]
    stats, log_probs = algo.update_actor(1, obs, actions, old_log_probs, torch.zeros(obs.shape[0]))
    assert stats[TRUST_ACCEPTED] == 0.0 and stats[TRUST_KL] == 0.0
    with torch.no_grad():
        assert torch.equal(log_probs, actor.log_prob(obs, actions))
    assert all(torch.equal(p, q) for p, q in zip(before, actor.parameters(), strict=True))


def test_nan_advantage_is_reported_with_the_agent() -> None:
    algo = make()
    obs, actions, old_log_probs, weights = on_policy_agent_batch(algo, agent=2)
    weights[5] = float("nan")
    with pytest.raises(NonFiniteLoss, match="loss/policy of agent 2 is nan"):
        algo.update_actor(2, obs, actions, old_log_probs, weights)


def test_every_agent_steps_in_the_sequential_update_and_the_critic_learns() -> None:
    algo = make("algo.order=default")
    batch = random_batch(256)
    with torch.no_grad():
        batch = batch._replace(
            old_log_probs=torch.stack(
                [a.log_prob(batch.obs[i], batch.actions[i]) for i, a in enumerate(algo.actors)]
            )
        )
    actors_before = [[p.clone() for p in a.parameters()] for a in algo.actors]
    critic_before = [p.clone() for p in algo.critic.parameters()]
    stats = algo.update(batch)
    for before, actor in zip(actors_before, algo.actors, strict=True):
        assert any(not torch.equal(p, q) for p, q in zip(before, actor.parameters(), strict=True))
    assert any(not torch.equal(p, q) for p, q in zip(critic_before, algo.critic.parameters(), strict=True))
    assert stats[TRUST_ACCEPTED] == 1.0 and 0.0 < stats[TRUST_KL] <= 0.01
    assert M.LOSS_VALUE in stats and M.FACTOR_MEAN in stats


@pytest.mark.parametrize(
    "override, message",
    [
        ("algo.kl_threshold=0", "algo.kl_threshold=0: must be a finite number > 0"),
        ("algo.cg_iters=0", "algo.cg_iters=0: must be an integer >= 1"),
        ("algo.backtrack_coef=1.5", "algo.backtrack_coef=1.5: must be a finite number in (0, 1)"),
        (
            "algo.order=semi_greedy",
            "algo.order='semi_greedy': must be one of random, default, specialization",
        ),
    ],
)
def test_bad_hatrpo_config_is_a_one_line_error(override: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        compose_config(["algo=hatrpo", override])
    assert str(info.value) == message


@pytest.mark.parametrize("env", ["HalfCheetah-6x1", "Ant-4x2"])
def test_two_iterations_on_mamujoco_are_deterministic(env: str, tmp_path: Path) -> None:
    runs = []
    for name in ("a", "b"):
        sink = MemorySink()
        train_run(compose_config(["algo=hatrpo", f"env={env}", *TINY_REAL]), tmp_path / name, sink)
        runs.append(
            [{k: v for k, v in r.items() if k not in M.TIMING_FIELDS} for r in sink.records[TOPIC_ITERATION]]
        )
    assert len(runs[0]) == 2
    assert runs[0] == runs[1]
    assert all(r[TRUST_ACCEPTED] > 0.0 for r in runs[0])
