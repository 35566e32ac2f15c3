"""MADPO = HAPPO + the mutual policy divergence: which terms exist when, what they compare, gradients."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest
import torch
from fake_vec_env import make_fake_vec_env
from test_happo import SPEC, random_batch

import madpo.config
import madpo.envs
from madpo import divergence
from madpo import metrics as M
from madpo.algos import make_algorithm
from madpo.config import compose_config
from madpo.sink import TOPIC_ITERATION, MemorySink
from madpo.train import train_run

TINY = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=300"]


def make(*overrides: str):
    cfg = compose_config(["algo=madpo", "train.hidden=[8,8]", "algo.divergence_samples=32", *overrides])
    return make_algorithm(cfg, SPEC, seed=5)


def record_terms(algo, monkeypatch: pytest.MonkeyPatch) -> list[tuple[int, str]]:
    """Which (agent, term) pairs the CS estimator is called for (one entry per estimated term)."""
    calls: list[tuple[int, str]] = []
    agents: list[int] = []  # the agent whose term was built last: the one being updated
    original, build = divergence.conditional_cs_divergences, algo.incentive_for

    def incentive_for(context, batch, agent, preceding):
        agents.append(agent)
        return build(context, batch, agent, preceding)

    def spy(states_p, actions_p, fixed_sides, sigma, **kwargs):
        for states_q, _, _ in fixed_sides:
            term = "intra" if algo.previous is not None and states_q is algo.previous.state else "inter"
            calls.append((agents[-1], term))
        return original(states_p, actions_p, fixed_sides, sigma, **kwargs)

    monkeypatch.setattr(algo, "incentive_for", incentive_for)
    monkeypatch.setattr(divergence, "conditional_cs_divergences", spy)
    return calls


def test_first_agent_has_no_inter_term_and_first_iteration_no_intra_term(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    algo = make("algo.order=default")
    calls = record_terms(algo, monkeypatch)
    first = algo.update(random_batch(seed=1))
    assert set(calls) == {(1, "inter"), (2, "inter")}
    assert M.DIV_INTER in first and M.DIV_INTRA not in first
    calls.clear()
    second = algo.update(random_batch(seed=2))
    assert set(calls) == {(0, "intra"), (1, "inter"), (1, "intra"), (2, "inter"), (2, "intra")}
    assert M.DIV_INTER in second and M.DIV_INTRA in second
    assert len(calls) == 5 * 5  # five terms, each at every one of the 5 PPO epochs


def test_preceding_agent_is_the_one_updated_just_before_in_this_iterations_order(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    algo = make()
    orders, pairs = [], []
    real_order, real_build = algo.agent_order, algo.incentive_for
    monkeypatch.setattr(algo, "agent_order", lambda: orders.append(real_order()) or orders[-1])
    monkeypatch.setattr(
        algo, "incentive_for", lambda c, b, a, p: pairs.append((a, p)) or real_build(c, b, a, p)
    )
    for seed in range(4):
        algo.update(random_batch(seed=seed))
    expected = [(o[k], o[k - 1] if k else None) for o in orders for k in range(3)]
    assert pairs == expected
    assert len({tuple(o) for o in orders}) > 1  # random order: the preceding agent changes


def test_previous_samples_are_the_agents_own_from_the_last_iteration() -> None:
    algo = make()
    batch = random_batch(seed=3)
    algo.update(batch)
    kept = algo.previous
    assert kept.state.shape[0] == 32
    rows = [(batch.state == s).all(1).nonzero().item() for s in kept.state]
    assert torch.equal(kept.actions, batch.actions[:, rows])  # every agent's own buffered actions
    clone = make()
    clone.load_state_dict(copy.deepcopy(algo.state_dict()))
    assert torch.equal(clone.previous.actions, kept.actions)
    nxt = random_batch(seed=4)
    assert algo.update(nxt) == clone.update(nxt)


def test_the_divergence_gradient_reaches_the_current_policy() -> None:
    algo = make("algo.sigma=1.0", "algo.order=default")
    batch = random_batch(seed=6)
    algo.update(batch)  # now there are previous samples
    incentive = algo.incentive_for(algo.begin_iteration(batch), batch, 1, 0)
    actor = algo.actors[1]
    for a in algo.actors:
        a.zero_grad(set_to_none=True)
    term = incentive(None)
    term.backward()
    assert term.item() != 0.0
    assert actor.std_param.grad.abs().sum() > 0
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.mean_net.parameters())
    assert algo.actors[0].std_param.grad is None  # the preceding agent's samples carry no gradient


@pytest.mark.parametrize("incentive", ["kl", "entropy"])
def test_alternative_incentives_give_finite_terms(incentive: str) -> None:
    algo = make(f"algo.incentive={incentive}", "algo.sigma=1.0")
    algo.update(random_batch(seed=1))
    stats = algo.update(random_batch(seed=2))
    values = [stats[k] for k in (M.DIV_INTER, M.DIV_INTRA, M.INCENTIVE) if k in stats]
    assert values and all(torch.isfinite(torch.tensor(v)) for v in values)
    assert stats[M.INCENTIVE] != 0.0


def test_incentive_none_is_exactly_happo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)
    runs = {}
    # MADPO's intrinsic reward replaces HAPPO's entropy bonus, so the HAPPO it reduces to has none
    happo = ["algo=happo", "algo.entropy_coef=0.0"]
    for name, overrides in {"happo": happo, "none": ["algo=madpo", "algo.incentive=none"]}.items():
        sink = MemorySink()
        train_run(compose_config([*overrides, *TINY]), tmp_path / name, sink)
        runs[name] = [
            {k: v for k, v in r.items() if k not in M.TIMING_FIELDS} for r in sink.records[TOPIC_ITERATION]
        ]
    assert runs["happo"] == runs["none"]
    cs = MemorySink()
    train_run(compose_config(["algo=madpo", "algo.sigma=1.0", *TINY]), tmp_path / "cs", cs)
    assert M.DIV_INTER in cs.records[TOPIC_ITERATION][0]


def make_released(*overrides: str):
    cfg = compose_config(
        ["algo=madpo_released", "train.hidden=[8,8]", "algo.divergence_samples=32", *overrides]
    )
    return make_algorithm(cfg, SPEC, seed=5)


def test_released_preset_uses_index_order_and_an_independent_actor_one_step_earlier(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    algo = make_released()
    assert type(algo).__name__ == "ReleasedMADPO"
    monkeypatch.setattr(algo, "agent_order", lambda: [2, 0, 1])
    inter_with: list[tuple[int, bool]] = []
    build = algo.incentive_for

    def spy(context, batch, agent, preceding):
        term = build(context, batch, agent, preceding)
        inter_with.append((agent, term.preceding_log_probs is not None))
        return term

    monkeypatch.setattr(algo, "incentive_for", spy)
    # HARL's old_actor is built with its own random weights: the very first step compares the actor with
    # an unrelated policy, and the step after with the actor itself one step earlier (much closer)
    assert not torch.equal(algo.step_earlier[0].mean_net[1].weight, algo.actors[0].mean_net[1].weight)
    batch = random_batch(seed=1)
    term = build(algo.begin_iteration(batch), batch, 0, None)
    unrelated = term(None).item()
    one_step = term(None).item()
    assert unrelated > 100 * abs(one_step) and unrelated > 1.0
    stats = algo.update(random_batch(seed=2))
    assert inter_with[-3:] == [(2, True), (0, False), (1, True)]  # preceding = index i-1, not update order
    assert stats[M.DIV_INTRA] > 0.0 and stats[M.DIV_INTER] > 0.0
    assert M.per_agent(M.DIV_INTER, 2) in stats and M.per_agent(M.DIV_INTER, 0) not in stats
    # the "earlier" copy trails the actor by one gradient step, and survives a checkpoint
    clone = make_released()
    clone.load_state_dict(copy.deepcopy(algo.state_dict()))
    nxt = random_batch(seed=3)
    monkeypatch.setattr(clone, "agent_order", lambda: [2, 0, 1])
    assert algo.update(nxt) == clone.update(nxt)


def test_released_preset_is_complete_and_ignores_the_paper_tables() -> None:
    for env, preset in (("Walker2d-6x1", "harl"), ("Ant-4x2", "plain")):
        cfg = compose_config(["algo=madpo_released", f"env={env}", f"preset={preset}"])
        assert (cfg.algo.lam, cfg.algo.sigma, cfg.algo.div_coef, cfg.algo.entropy_coef) == (
            0.05,
            1.0,
            1000.0,
            0.0,
        )
        train = cfg.train
        assert list(train.hidden) == [256, 256] and (train.actor_lr, train.clip) == (0.0005, 0.2)
        assert (train.std, train.layer_norm, train.obs_standardize) == ("sigmoid", True, True)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("algo.kernel_actions=tanh", "algo.kernel_actions='tanh': must be one of executed, raw"),
        ("algo.runaway_factor=0", "algo.runaway_factor=0: must be a finite number > 0"),
        ("algo.divergence_samples=1", "algo.divergence_samples=1: must be an integer >= 2"),
    ],
)
def test_madpo_options_are_validated(override: str, message: str) -> None:
    with pytest.raises(madpo.config.ConfigError, match=re.escape(message)):
        compose_config(["algo=madpo", override])
    with pytest.raises(madpo.config.ConfigError, match="unknown config key 'algo.variant'"):
        compose_config(["algo=madpo", "algo.variant=released"])  # the released code is algo=madpo_released


def own_forward_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make MADPO's incentive run its own forward on the subset instead of taking rows of PPO's."""
    from madpo.algos.base import Incentive
    from madpo.algos.madpo import MutualDivergence

    monkeypatch.setattr(
        MutualDivergence,
        "means",
        lambda self, obs, batch_mean, subset: Incentive.means(self, obs, None, subset),
    )


def test_incentive_from_the_reused_batch_forward_equals_its_own_forward(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """MADPO takes the incentive's action means from PPO's forward on the batch (handed over by the actor
    update); the update must be what a separate forward on the subset gives, up to float rounding of the
    gradient."""
    # sigma 1: a well-conditioned estimate (at 1e3 it is ~1e-8, all rounding noise)
    torch.manual_seed(0)  # network init draws from torch's global generator (train_run seeds it)
    reusing = make("algo.sigma=1.0")
    own_forward_only(monkeypatch)
    torch.manual_seed(0)
    separate = make("algo.sigma=1.0")
    for seed in (1, 2):  # the second update has both the inter and the intra term
        stats_reusing = reusing.update(random_batch(seed=seed))
        stats_separate = separate.update(random_batch(seed=seed))
        for key in (M.DIV_INTER, M.DIV_INTRA):
            if key in stats_separate:
                assert stats_reusing[key] == pytest.approx(stats_separate[key], rel=1e-5, abs=1e-12)
    for actor_reusing, actor_separate in zip(reusing.actors, separate.actors, strict=True):
        for p_reusing, p_separate in zip(
            actor_reusing.parameters(), actor_separate.parameters(), strict=True
        ):
            torch.testing.assert_close(p_reusing, p_separate, rtol=1e-5, atol=1e-6)


def test_the_gradient_ratio_measured_on_the_subset_equals_the_full_backward(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """With the batch forward reused, the incentive's gradient for the monitor is carried through a forward
    on the subset rows only; it must equal autograd's gradient through the incentive's own forward (the
    path taken without the reuse), agent by agent."""
    torch.manual_seed(0)
    reusing = make("algo.sigma=1.0")
    own_forward_only(monkeypatch)
    torch.manual_seed(0)
    separate = make("algo.sigma=1.0")
    for seed in (1, 2):
        stats_reusing = reusing.update(random_batch(seed=seed))
        stats_separate = separate.update(random_batch(seed=seed))
        keys = [k for k in stats_separate if k.startswith(M.INCENTIVE_GRAD_RATIO)]
        assert len(keys) >= 2 * SPEC.n_agents  # mean and max, over agents and per agent, on every update
        for key in keys:
            assert stats_reusing[key] == pytest.approx(stats_separate[key], rel=1e-4), key


@pytest.mark.parametrize("sigma", [0.05, 3.0])
def test_fused_terms_equal_separate_estimates_in_value_and_gradient(sigma: float) -> None:
    # sigma 0.05 puts the terms on the float64 log-space path; one fixed term is cached, one is not.
    gen = torch.Generator().manual_seed(3)
    states, other_states = (
        torch.randn(30, 4, generator=gen, dtype=torch.float64),
        torch.randn(25, 4, generator=gen, dtype=torch.float64),
    )
    actions, inter_actions, intra_actions = (
        torch.randn(k, 2, generator=gen, dtype=torch.float64) for k in (30, 30, 25)
    )
    inter_grams = divergence.state_grams(states, states, sigma, actions_q=inter_actions)
    sides = [(states, inter_actions, inter_grams), (other_states, intra_actions, None)]
    fused_actions, separate_actions = actions.clone().requires_grad_(), actions.clone().requires_grad_()
    fused = divergence.conditional_cs_divergences(states, fused_actions, sides, sigma)
    separate = [
        divergence.conditional_cs_divergence(states, separate_actions, sq, aq, sigma, state_grams=grams)
        for sq, aq, grams in sides
    ]
    (2.0 * fused[0] - 0.5 * fused[1]).backward()
    (2.0 * separate[0] - 0.5 * separate[1]).backward()
    for f, s in zip(fused, separate, strict=True):
        torch.testing.assert_close(f, s, rtol=1e-9, atol=1e-12)
    torch.testing.assert_close(fused_actions.grad, separate_actions.grad, rtol=1e-9, atol=1e-12)
    assert fused_actions.grad.abs().sum() > 0


def test_fused_terms_reject_state_grams_of_other_current_states() -> None:
    gen = torch.Generator().manual_seed(4)
    states, other_states, actions = (torch.randn(20, 3, generator=gen) for _ in range(3))
    sides = [(states, actions, None), (states, actions, divergence.state_grams(other_states, states, 2.0))]
    with pytest.raises(ValueError, match="fixed side 1's state_grams are for other states_p"):
        divergence.conditional_cs_divergences(states, actions, sides, 2.0)
