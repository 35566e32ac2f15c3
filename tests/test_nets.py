"""The networks: HARL's feature normalisation (train.layer_norm), and the stacked rollout actors."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from fake_vec_env import FakeVecEnv, make_fake_vec_env
from test_happo import SPEC
from test_hatrpo import on_policy_agent_batch

import madpo.envs
from madpo import checkpoint
from madpo import metrics as M
from madpo.algos import make_algorithm, registered
from madpo.algos.hatrpo import TRUST_ACCEPTED
from madpo.config import ConfigError, compose_config
from madpo.divergence import gaussian_kl
from madpo.nets import Critic, GaussianActor, NormalisedObs, StackedActors, mlp
from madpo.run_files import CHECKPOINT_FILE
from madpo.sink import TOPIC_ITERATION, MemorySink
from madpo.train import train_run

TINY = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=200"]


@pytest.fixture
def fake_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)


def layer_types(net: torch.nn.Sequential) -> list[type]:
    return [type(m) for m in net]


def test_layer_norm_network_is_harls_shape_with_unit_scale_and_zero_shift() -> None:
    net = mlp(10, [32, 16], 3, final_gain=0.01, layer_norm=True)
    L, R, N = torch.nn.Linear, torch.nn.ReLU, torch.nn.LayerNorm
    assert layer_types(net) == [N, L, R, N, L, R, N, L]
    norms = [m for m in net if isinstance(m, N)]
    assert [tuple(m.weight.shape) for m in norms] == [(10,), (32,), (16,)]
    assert all(torch.equal(m.weight, torch.ones_like(m.weight)) for m in norms)
    assert all(torch.equal(m.bias, torch.zeros_like(m.bias)) for m in norms)
    linears = [m for m in net if isinstance(m, L)]
    assert [tuple(m.weight.shape) for m in linears] == [(32, 10), (16, 32), (3, 16)]
    # orthogonal init kept: rows orthonormal up to the gain (each weight is wide or square here, or tall)
    for layer, gain in zip(linears, [math.sqrt(2.0), math.sqrt(2.0), 0.01], strict=True):
        w = layer.weight.detach()
        gram = w.T @ w if w.shape[0] >= w.shape[1] else w @ w.T
        torch.testing.assert_close(gram, gain**2 * torch.eye(gram.shape[0]), rtol=0, atol=1e-5)
        assert torch.equal(layer.bias, torch.zeros_like(layer.bias))


def test_layer_norms_draw_no_random_numbers_so_linear_weights_are_the_same_either_way() -> None:
    torch.manual_seed(5)
    plain = GaussianActor(9, 2, [16, 16], init_std=0.5, final_gain=0.01)
    torch.manual_seed(5)
    normed = GaussianActor(9, 2, [16, 16], init_std=0.5, final_gain=0.01, layer_norm=True)
    assert not any(isinstance(m, torch.nn.LayerNorm) for m in plain.modules())
    assert layer_types(plain.mean_net) == [torch.nn.Linear, torch.nn.ReLU] * 2 + [torch.nn.Linear]
    for a, b in zip(plain.linear_layers(), normed.linear_layers(), strict=True):
        assert torch.equal(a.weight, b.weight) and torch.equal(a.bias, b.bias)
    extra = sum(p.numel() for p in normed.parameters()) - sum(p.numel() for p in plain.parameters())
    assert extra == 2 * (9 + 16 + 16)


def test_input_layer_norm_makes_the_actor_and_critic_blind_to_the_scale_and_offset_of_their_input() -> None:
    torch.manual_seed(0)
    x = torch.randn(32, 9)
    for layer_norm in (False, True):
        actor = GaussianActor(9, 2, [16, 16], init_std=0.5, final_gain=1.0, layer_norm=layer_norm)
        critic = Critic(9, [16, 16], layer_norm=layer_norm)
        for net in (actor, critic):
            with torch.no_grad():
                same = torch.allclose(net(x), net(50.0 * x + 3.0), rtol=1e-4, atol=1e-5)
            assert same == layer_norm


def random_affine(actor: GaussianActor, seed: int) -> None:
    """Move every parameter off its init, so stacking must keep each agent's own LayerNorm affine."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=g))


@pytest.mark.parametrize("layer_norm", [False, True])
def test_stacked_actors_give_the_per_agent_actors_means(layer_norm: bool) -> None:
    torch.manual_seed(1)
    actors = [GaussianActor(7, 2, [16, 8], 0.5, 0.01, layer_norm) for _ in range(4)]
    for i, actor in enumerate(actors):
        random_affine(actor, seed=i)
    obs = torch.randn(4, 25, 7)
    stacked = StackedActors(actors)
    with torch.no_grad():
        expected = torch.stack([actor(obs[i]) for i, actor in enumerate(actors)])
    torch.testing.assert_close(stacked.mean(obs), expected, rtol=1e-6, atol=1e-6)
    assert torch.equal(stacked.log_std[:, 0], torch.stack([a.log_std for a in actors]).detach())


@pytest.mark.parametrize("layer_norm", [False, True])
def test_a_normalised_batch_gives_the_modules_means_bit_for_bit_and_their_gradients(layer_norm: bool) -> None:
    # the update's path (inputs normalised once, the input LayerNorm folded into the first layer's
    # products) against autograd through the modules
    torch.manual_seed(3)
    actor = GaussianActor(23, 1, [32, 16], 0.5, 0.01, layer_norm)
    random_affine(actor, seed=4)
    obs = torch.randn(500, 23) * 3 + 1
    weights = torch.randn(500, 1)
    prepared = actor.normalised(obs)
    assert (prepared is obs) != layer_norm
    if layer_norm:
        assert isinstance(prepared, NormalisedObs) and not prepared.rows.requires_grad
    mean = actor(prepared)
    assert torch.equal(mean, actor(obs))
    assert torch.equal(actor(prepared[10:20]), actor(obs[10:20]))
    gradients = []
    for forward in (lambda: actor(obs), lambda: actor(prepared)):
        actor.zero_grad(set_to_none=True)
        (forward() * weights).sum().backward()
        gradients.append([p.grad.clone() for p in actor.mean_net.parameters()])
    for modules, folded in zip(*gradients, strict=True):
        torch.testing.assert_close(folded, modules, rtol=1e-4, atol=1e-5 * modules.abs().max().item())
    double = GaussianActor(23, 1, [32, 16], 0.5, 0.01, layer_norm).double()
    double.load_state_dict(actor.state_dict())
    obs64, weights64 = obs.double(), weights.double()
    expected = torch.autograd.grad((double(obs64) * weights64).sum(), list(double.mean_net.parameters()))
    folded = double(double.normalised(obs64))
    found = torch.autograd.grad((folded * weights64).sum(), list(double.mean_net.parameters()))
    for a, b in zip(found, expected, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


def test_stacked_actors_keep_a_snapshot_and_accept_a_shared_actor() -> None:
    torch.manual_seed(2)
    shared = GaussianActor(5, 1, [8], 0.5, 0.01, layer_norm=True)
    random_affine(shared, seed=0)
    obs = torch.randn(3, 10, 5)
    stacked = StackedActors([shared] * 3)  # MAPPO: every agent uses the same actor
    before = stacked.mean(obs)
    with torch.no_grad():
        torch.testing.assert_close(before, torch.stack([shared(o) for o in obs]), rtol=1e-6, atol=1e-6)
        shared.mean_net[0].weight.mul_(2.0)  # a later optimiser step does not reach the snapshot
    assert torch.equal(stacked.mean(obs), before)


def test_stacked_actors_refuse_actors_with_different_layers() -> None:
    plain = GaussianActor(5, 1, [8], 0.5, 0.01)
    normed = GaussianActor(5, 1, [8], 0.5, 0.01, layer_norm=True)
    with pytest.raises(ValueError, match="same layers"):
        StackedActors([plain, normed])


@pytest.mark.parametrize("algo", registered())
def test_the_option_reaches_every_algorithms_actors_and_critic(algo: str) -> None:
    for layer_norm in (False, True):
        cfg = compose_config([f"algo={algo}", "train.hidden=[8,8]", f"train.layer_norm={layer_norm}"])
        model = make_algorithm(cfg, SPEC, seed=0)
        for net in [*model.actors, model.critic]:
            count = sum(isinstance(m, torch.nn.LayerNorm) for m in net.modules())
            assert count == (3 if layer_norm else 0)


@pytest.mark.parametrize("value", ["1", "yes", "'true'"])
def test_layer_norm_must_be_a_bool(value: str) -> None:
    with pytest.raises(ConfigError, match=r"^train\.layer_norm=.*must be true or false$"):
        compose_config([f"train.layer_norm={value}"])


def test_hatrpo_trust_region_step_covers_the_layer_norm_parameters() -> None:
    cfg = compose_config(
        ["algo=hatrpo", "train.hidden=[8,8]", "train.layer_norm=true", "algo.kl_threshold=0.01"]
    )
    algo = make_algorithm(cfg, SPEC, seed=3)
    actor = algo.actors[0]
    obs, actions, old_log_probs, weights = on_policy_agent_batch(algo)
    norms_before = [m.weight.detach().clone() for m in actor.mean_net if isinstance(m, torch.nn.LayerNorm)]
    with torch.no_grad():
        old_mean, old_log_std = actor(obs), actor.log_std.clone()
    stats = algo.update_actor(0, obs, actions, old_log_probs, weights).stats
    assert stats[TRUST_ACCEPTED] == 1.0
    with torch.no_grad():
        kl = float(gaussian_kl(old_mean, old_log_std, actor(obs), actor.log_std).mean())
    assert 0.0 < kl <= 0.01 * (1 + 1e-4)
    norms_after = [m.weight for m in actor.mean_net if isinstance(m, torch.nn.LayerNorm)]
    assert all(not torch.equal(a, b) for a, b in zip(norms_before, norms_after, strict=True))


@pytest.mark.parametrize("algo", registered())
def test_every_algorithm_trains_two_iterations_with_layer_norm(
    algo: str, tmp_path: Path, fake_env: None
) -> None:
    sink = MemorySink()
    train_run(compose_config([f"algo={algo}", *TINY, "train.layer_norm=true"]), tmp_path, sink)
    records = sink.records[TOPIC_ITERATION]
    assert [r[M.ITERATION] for r in records] == [0, 1]
    assert all(math.isfinite(r[M.LOSS_POLICY]) and math.isfinite(r[M.LOSS_VALUE]) for r in records)
    state = checkpoint.load(tmp_path / CHECKPOINT_FILE)["algo"]
    # the critic's input LayerNorm (net.0) has been trained away from its unit init
    critic_norm = state["critic"]["net.0.weight"]
    assert critic_norm.shape == (FakeVecEnv.state_dim,) and not torch.equal(
        critic_norm, torch.ones_like(critic_norm)
    )
    assert all("mean_net.0.weight" in actor for actor in state["actors"])
