"""The incentive monitor measures what MADPO's term weighs in each update, and never changes training."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest
import torch
from fake_vec_env import make_fake_vec_env
from omegaconf import OmegaConf
from test_happo import SPEC, random_batch

import madpo.envs
from madpo import divergence
from madpo import metrics as M
from madpo.algos import make_algorithm
from madpo.algos.monitor import MonitoredIncentive, global_norm
from madpo.config import ConfigError, compose_config, to_yaml, upgrade_config
from madpo.sink import TOPIC_ITERATION, MemorySink
from madpo.train import train_run

TINY = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=400"]


def make(*overrides: str):
    cfg = compose_config(["algo=madpo", "train.hidden=[8,8]", "algo.divergence_samples=32", *overrides])
    return make_algorithm(cfg, SPEC, seed=5)


def flat(actor: torch.nn.Module) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for p in actor.parameters()])


def test_the_gradient_ratio_is_logged_for_every_agent_on_every_step() -> None:
    algo = make("algo.sigma=1.0")
    algo.update(random_batch(seed=1))
    stats = algo.update(random_batch(seed=2))
    for agent in range(SPEC.n_agents):
        mean = stats[M.per_agent(M.INCENTIVE_GRAD_RATIO, agent)]
        largest = stats[M.per_agent(M.INCENTIVE_GRAD_RATIO_MAX, agent)]
        assert 0.0 < mean <= largest
    assert "incentive/share" not in stats  # the first-step loss share is gone


def test_the_ratio_is_the_norm_of_the_terms_gradient_over_the_surrogates() -> None:
    """A linear actor: surrogate w.u has gradient u (|u| = 5), the term |w|^2 / 2 has gradient w (|w| = 3)."""

    class Term:
        def __init__(self, actor):
            self.actor, self.estimates, self.diagnostics, self.bound = actor, {}, {}, None

        def __call__(self, batch_mean):
            return 0.5 * self.actor.weight.square().sum()

        def gradients(self, value):
            return torch.autograd.grad(value, [self.actor.weight], retain_graph=True)

    from madpo.algos.monitor import IncentiveMonitor

    actor = torch.nn.Linear(3, 1, bias=False)
    with torch.no_grad():
        actor.weight.copy_(torch.tensor([[1.0, 2.0, 2.0]]))
    monitor = IncentiveMonitor(OmegaConf.create({}))
    monitor.begin_iteration(1)
    monitored = MonitoredIncentive(monitor, Term(actor), agent=0)
    surrogate = (actor.weight * torch.tensor([[0.0, 3.0, 4.0]])).sum()
    (surrogate - monitored(surrogate, None)).backward()
    monitored.measure()
    monitored.finish()
    assert monitor.end_iteration()[M.INCENTIVE_GRAD_RATIO] == pytest.approx(3.0 / 5.0)


def test_an_agent_whose_surrogate_is_zero_at_ratio_one_does_not_read_as_dominated() -> None:
    """The first agent of the order has factor 1 and normalised advantages of mean 0: its surrogate's value
    at ratio 1 is about 0, which made the old first-step loss share read 1. Its gradient is not 0."""
    algo = make("algo.sigma=30.0", "algo.order=default")
    algo.update(random_batch(seed=1))
    stats = algo.update(random_batch(seed=2))
    ratios = [stats[M.per_agent(M.INCENTIVE_GRAD_RATIO, agent)] for agent in range(SPEC.n_agents)]
    assert all(r < 0.1 for r in ratios), ratios
    assert ratios[0] < 10 * max(ratios[1:])  # agent 0, first of the order, like the others


def test_the_update_repeated_without_the_term_is_happos_step_bit_for_bit() -> None:
    algo = make("algo.sigma=1.0", "algo.order=default", "algo.effect_every=1")
    algo.update(random_batch(seed=1))
    batch = random_batch(seed=2)
    before = copy.deepcopy(algo)
    stats = algo.update(batch)
    # HAPPO's step of agent 0 (first of the order: factor 1) from the same start, no term
    advantages = before.normalized_advantages(batch)
    before.update_actor(0, batch.obs[0], batch.actions[0], batch.old_log_probs[0], advantages)
    assert torch.equal(algo.monitor.steps_without[0], flat(before.actors[0]))
    assert not torch.equal(flat(algo.actors[0]), flat(before.actors[0]))  # the term did change the step
    for agent in range(SPEC.n_agents):
        assert stats[M.per_agent(M.INCENTIVE_EFFECT, agent)] > 0.0
        assert math.isfinite(stats[M.per_agent(M.INCENTIVE_EFFECT_KL, agent)])


def test_measuring_the_effect_does_not_change_training(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)
    runs = {}
    for every in (0, 1):
        sink = MemorySink()
        overrides = ["algo=madpo", "algo.sigma=1.0", f"algo.effect_every={every}", *TINY]
        train_run(compose_config(overrides), tmp_path / str(every), sink)
        runs[every] = [
            {k: v for k, v in r.items() if k not in M.TIMING_FIELDS and not k.startswith("incentive/effect")}
            for r in sink.records[TOPIC_ITERATION]
        ]
    assert runs[0] == runs[1]
    assert len(runs[1]) == 4


def test_the_effect_is_measured_every_effect_every_updates() -> None:
    algo = make("algo.sigma=1.0", "algo.effect_every=2")
    measured = [M.INCENTIVE_EFFECT in algo.update(random_batch(seed=seed)) for seed in range(5)]
    assert measured == [True, False, True, False, True]
    clone = make("algo.sigma=1.0", "algo.effect_every=2")
    clone.load_state_dict(copy.deepcopy(algo.state_dict()))  # the count survives a checkpoint
    assert M.INCENTIVE_EFFECT not in clone.update(random_batch(seed=9))


def test_a_tiny_kernel_width_changes_the_update_and_a_huge_one_does_not() -> None:
    effects = {}
    for sigma in (0.3, 1e3):
        algo = make(f"algo.sigma={sigma}", "algo.effect_every=1", "algo.order=default")
        algo.update(random_batch(seed=1))
        effects[sigma] = algo.update(random_batch(seed=2))[M.INCENTIVE_EFFECT]
    assert effects[1e3] < 0.01  # negligible: under 1 % of the step
    assert effects[0.3] > 0.1


def test_incentive_target_sets_the_coefficient_to_the_wanted_gradient_ratio() -> None:
    algo = make("algo.sigma=1.0", "algo.incentive_target=0.3", "train.ppo_epochs=1")
    algo.update(random_batch(seed=1))
    stats = algo.update(random_batch(seed=2))
    for agent in range(SPEC.n_agents):  # one gradient step: the ratio measured is the one that set it
        assert stats[M.per_agent(M.INCENTIVE_GRAD_RATIO, agent)] == pytest.approx(0.3, rel=1e-4)
    assert stats[M.INCENTIVE_COEF] != 1.0


def test_a_coefficient_set_against_a_term_without_gradient_is_not_logged() -> None:
    """Iteration 0's first agent has no policy to diverge from: its term has no gradient, and the bound
    its coefficient then takes (1e4) multiplies zero; the log leaves it out, not in the agents' mean."""
    algo = make("algo.sigma=1.0", "algo.incentive_target=0.3", "algo.order=default")
    first = algo.update(random_batch(seed=1))
    assert M.per_agent(M.INCENTIVE_COEF, 0) not in first
    others = [first[M.per_agent(M.INCENTIVE_COEF, agent)] for agent in range(1, SPEC.n_agents)]
    assert first[M.INCENTIVE_COEF] == pytest.approx(sum(others) / len(others))
    second = algo.update(random_batch(seed=2))  # now the first agent has last iteration's policy
    assert 0 < second[M.per_agent(M.INCENTIVE_COEF, 0)] < 1e4


def test_incentive_coef_scales_the_term_and_leaves_the_estimates() -> None:
    algo = make("algo.sigma=1.0", "algo.incentive=kl", "algo.incentive_coef=4.0")  # kl: no noise drawn
    batch = random_batch(seed=1)
    term = algo.incentive_for(algo.begin_iteration(batch), batch, 1, 0)
    algo.monitor.begin_iteration(0)
    raw = term(None)
    weighted = MonitoredIncentive(algo.monitor, term, agent=1)(torch.zeros(()), None)
    assert weighted.item() == pytest.approx(4.0 * raw.item(), rel=1e-6)
    stats = algo.monitor.end_iteration()
    assert stats[M.INCENTIVE_COEF] == 4.0 and stats[M.DIV_INTER] == term.estimates[M.DIV_INTER]


def test_stored_preceding_samples_are_the_preceding_agents_batch_actions(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    algo = make("algo.sigma=1.0", "algo.order=default", "algo.preceding_samples=stored")
    batch = random_batch(seed=1)
    seen = []
    original = divergence.conditional_cs_divergences

    def spy(states_p, actions_p, fixed_sides, sigma, **kwargs):
        seen.append(fixed_sides[0][1])
        return original(states_p, actions_p, fixed_sides, sigma, **kwargs)

    monkeypatch.setattr(divergence, "conditional_cs_divergences", spy)
    context = algo.begin_iteration(batch)
    term = algo.incentive_for(context, batch, 1, 0)
    term(None)
    stored = algo.kernel_view(0, batch.actions[0, context.subset])
    assert torch.equal(seen[-1], stored)
    fresh = make("algo.sigma=1.0", "algo.order=default")
    fresh_term = fresh.incentive_for(fresh.begin_iteration(batch), batch, 1, 0)
    assert not torch.equal(fresh_term.inter.actions, stored)


def test_separate_state_and_action_widths_reach_the_estimator(monkeypatch: pytest.MonkeyPatch) -> None:
    algo = make("algo.sigma=1.0", "algo.state_sigma=4.0", "algo.action_sigma=0.5", "algo.order=default")
    widths = []
    original = divergence.conditional_cs_divergences

    def spy(states_p, actions_p, fixed_sides, sigma, **kwargs):
        widths.append((sigma, kwargs["state_sigma"], fixed_sides[0][2].sigma))
        return original(states_p, actions_p, fixed_sides, sigma, **kwargs)

    monkeypatch.setattr(divergence, "conditional_cs_divergences", spy)
    algo.update(random_batch(seed=1))
    assert widths and set(widths) == {(0.5, 4.0, 4.0)}


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("algo.state_sigma=0", "algo.state_sigma=0: must be a finite number > 0"),
        ("algo.action_sigma=-1.0", "algo.action_sigma=-1.0: must be a finite number > 0"),
        ("algo.incentive_coef=0", "algo.incentive_coef=0: must be a finite number > 0"),
        ("algo.incentive_target=inf", "algo.incentive_target=inf: must be a finite number > 0"),
        ("algo.preceding_samples=old", "algo.preceding_samples='old': must be one of fresh, stored"),
        ("algo.effect_every=-1", "algo.effect_every=-1: must be an integer >= 0"),
    ],
)
def test_the_knobs_are_validated(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        compose_config(["algo=madpo", override])
    compose_config(["algo=madpo", "algo.state_sigma=null", "algo.incentive_target=0.1"])


def test_a_madpo_config_from_before_the_knobs_upgrades_to_todays() -> None:
    today = compose_config(["algo=madpo", "env=HalfCheetah-6x1"])
    data = OmegaConf.to_container(today, resolve=False)
    for key in ("state_sigma", "action_sigma", "incentive_coef", "incentive_target", "preceding_samples"):
        del data["algo"][key]
    del data["algo"]["effect_every"]
    assert to_yaml(upgrade_config(OmegaConf.create(data))) == to_yaml(today)


def test_global_norm() -> None:
    assert global_norm((torch.tensor([3.0]), None, torch.tensor([[4.0]]))) == 5.0


@pytest.mark.slow
@pytest.mark.parametrize(("sigma", "word"), [(1.0, "dominant"), (1e3, "negligible")])
def test_on_halfcheetah_sigma_one_reads_dominant_and_table_twos_sigma_negligible(
    tmp_path: Path, sigma: float, word: str
) -> None:
    from harness.report.sections.incentive import verdict

    sink = MemorySink()
    overrides = ["algo=madpo", "env=HalfCheetah-6x1", f"algo.sigma={sigma}", "algo.effect_every=1"]
    train_run(compose_config([*overrides, "budget=smoke", "budget.total_steps=12000"]), tmp_path, sink)
    records = sink.records[TOPIC_ITERATION][1:]  # from iteration 1 every agent has both terms
    effect = sorted(r[M.INCENTIVE_EFFECT] for r in records)[len(records) // 2]
    assert verdict(effect).startswith(word), effect
