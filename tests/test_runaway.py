"""Why MADPO's incentive ran away at a small sigma, and what stops it (madpo/algos/madpo.py, kernel_actions).

The Eq. 11 estimate on raw actions has no maximum: pushing pi's actions away from a fixed policy's grows
it like distance^2 / sigma^2 with a gradient that grows too, so gradient ascent never stops. On the
actions the environment executes (clamped to the action box) it is bounded by box_bound and a sample
outside the box has no gradient, so the same ascent stops at the box.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch
from fake_vec_env import make_fake_vec_env
from test_happo import SPEC, random_batch

import madpo.envs
from madpo import divergence
from madpo.algos import make_algorithm
from madpo.algos.base import NonFiniteLoss
from madpo.algos.madpo import box_bound
from madpo.config import compose_config
from madpo.sink import MemorySink
from madpo.train import TrainingError, train_run


def ascend(executed: bool, steps: int = 300, sigma: float = 1.0) -> tuple[list[float], float]:
    """Maximise D(pi || pi-bar) over pi's mean, as the incentive does; returns the estimates and the mean."""
    gen = torch.Generator().manual_seed(0)
    n = 64
    states = torch.randn(n, 3, generator=gen)
    fixed = (0.3 * torch.randn(n, 1, generator=gen)).clamp(-1, 1)
    grams = divergence.state_grams(states, states, sigma, actions_q=fixed)
    mean = torch.zeros(1, requires_grad=True)
    optim = torch.optim.Adam([mean], lr=0.05)
    values = []
    for _ in range(steps):
        actions = mean + 0.37 * torch.randn(n, 1, generator=gen)
        if executed:
            actions = actions.clamp(-1.0, 1.0)
        value = divergence.conditional_cs_divergence(states, actions, states, fixed, sigma, state_grams=grams)
        optim.zero_grad()
        (-value).backward()
        optim.step()
        values.append(value.item())
    return values, mean.item()


def test_raw_action_divergence_has_no_maximum_and_executed_actions_bound_it() -> None:
    bound = box_bound([-1.0], [1.0], 1.0)  # 4: the box's squared diagonal over sigma^2
    raw, raw_mean = ascend(executed=False)
    assert raw[-1] > 10 * bound and abs(raw_mean) > 10  # still climbing: no maximum to stop at
    assert raw[-1] > raw[len(raw) // 2] * 1.5
    executed, executed_mean = ascend(executed=True)
    assert max(executed) <= bound * (1 + 1e-6) and max(executed) > 0.5  # it acts, within its bound
    assert abs(executed_mean) < 5  # the ascent stalls once the samples leave the box


def test_a_raw_kernel_run_ends_with_a_one_line_diagnosis_not_a_nan(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)
    common = [
        "algo=madpo",
        "algo.sigma=0.3",
        "train.actor_lr=0.01",
        "train.n_envs=2",
        "train.rollout_steps=50",
        "train.hidden=[16,16]",
        "algo.divergence_samples=64",
        "budget.total_steps=6000",
    ]
    with pytest.raises(TrainingError) as raised:
        train_run(compose_config([*common, "algo.kernel_actions=raw"]), tmp_path / "raw", MemorySink())
    message = str(raised.value)
    assert "\n" not in message
    assert re.match(
        r"iteration \d+: the (inter|intra)-agent divergence of agent \d grew from [\d.e+-]+ at iteration \d+ "
        r"to [\d.e+-]+, \d+x the [\d.]+ that executed actions can give at sigma=0.3 \(action means up to ",
        message,
    ), message
    # the same run on executed actions stays within its bound and finishes
    sink = MemorySink()
    summary = train_run(compose_config(common), tmp_path / "executed", sink)
    assert summary["iterations"] == 60
    bound = box_bound([-1.0, -1.0], [1.0, 1.0], 0.3)
    assert max(r.get("div/inter", 0.0) for r in sink.records["iteration"]) <= bound * (1 + 1e-5)
    outside = [r["incentive/outside_box"] for r in sink.records["iteration"] if "incentive/outside_box" in r]
    assert (
        outside
        and all(0.0 <= v <= 1.0 for v in outside)
        and "incentive/outside_box/agent1" in sink.records["iteration"][-1]
    )


def test_a_nan_loss_names_the_term_that_grew_most_beside_it() -> None:
    cfg = compose_config(["algo=madpo", "train.hidden=[8,8]", "algo.divergence_samples=32", "algo.sigma=1.0"])
    algo = make_algorithm(cfg, SPEC, seed=5)
    algo.agent_order = lambda: [0, 1, 2]
    algo.update(random_batch(seed=1))
    with torch.no_grad():  # the last agent's actor breaks after the first two have logged their terms
        algo.actors[2].mean_net[-1].bias.fill_(float("nan"))
    pattern = (
        r"loss/policy of agent 2 is nan; the (inter|intra)-agent divergence of agent [01] had grown from "
        r"[\d.e+-]+ at iteration [01] to [\d.e+-]+$"
    )
    with pytest.raises(NonFiniteLoss, match=pattern):
        algo.update(random_batch(seed=2))


def test_a_nan_loss_of_the_released_preset_names_its_divergence_term_and_how_far_the_means_went() -> None:
    """The released objective has no maximum either; its nan must not read as a learning-rate problem."""
    cfg = compose_config(["algo=madpo_released", "train.hidden=[8,8]", "algo.divergence_samples=32"])
    algo = make_algorithm(cfg, SPEC, seed=5)
    algo.agent_order = lambda: [0, 1, 2]
    batch = random_batch(seed=1)._replace(
        old_means=torch.full((3, 64, 2), 0.5).index_fill(1, torch.tensor([7]), -31.0)
    )
    with torch.no_grad():
        algo.actors[2].mean_net[-1].bias.fill_(float("nan"))
    pattern = (
        r"loss/policy of agent 2 is nan; the released divergence term \(x div_coef 1000\) had driven the "
        r"rollout's action means to \|mean\| up to 31 against an action box of \+-1$"
    )
    with pytest.raises(NonFiniteLoss, match=pattern):
        algo.update(batch)
