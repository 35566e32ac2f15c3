"""The HARL defaults (preset=harl), the old behaviour (preset=plain), and HARL's tuned per-scenario values."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from madpo.config import compose_config
from madpo.envs import make_vec_env
from madpo.nets import GaussianActor
from madpo.observations import standardize_rows
from madpo.train import build


def test_harl_preset_is_the_default_and_plain_is_the_trainer_before_it() -> None:
    harl, plain = compose_config([]).train, compose_config(["preset=plain"]).train
    assert (harl.obs_standardize, harl.std, harl.layer_norm, harl.action_map) == (
        True,
        "sigmoid",
        True,
        "affine",
    )
    assert (harl.std_x_coef, harl.std_y_coef) == (1.0, 0.5)
    assert (plain.obs_standardize, plain.std, plain.layer_norm, plain.action_map) == (
        False,
        "exp",
        False,
        "clip",
    )
    assert plain.init_std == 0.5


@pytest.mark.parametrize(
    ("algo", "env", "key", "harl", "plain"),
    [
        ("happo", "HalfCheetah-6x1", "entropy_coef", 0.01, 0.0),  # HARL's default (no tuned config)
        ("happo", "Ant-4x2", "entropy_coef", 0.0, 0.0),  # HARL's tuned Ant-v2-4x2
        ("happo", "Walker2d-6x1", "entropy_coef", 0.01, 0.0),
        ("happo", "Humanoid-17x1", "entropy_coef", 0.0, 0.0),
        ("mappo", "Walker2d-2x3", "entropy_coef", 0.0, 0.0),
        ("mappo", "Ant-2x4", "entropy_coef", 0.01, 0.0),
        ("hatrpo", "Ant-4x2", "kl_threshold", 0.005, 0.01),
        ("hatrpo", "Walker2d-6x1", "kl_threshold", 0.005, 0.01),
        ("hatrpo", "HalfCheetah-6x1", "kl_threshold", 0.01, 0.01),
        ("madpo", "HalfCheetah-6x1", "entropy_coef", 0.0, 0.0),  # the incentive replaces the entropy bonus
    ],
)
def test_tuned_values_per_algorithm_and_scenario(
    algo: str, env: str, key: str, harl: float, plain: float
) -> None:
    assert compose_config([f"algo={algo}", f"env={env}"]).algo[key] == harl
    assert compose_config([f"algo={algo}", f"env={env}", "preset=plain"]).algo[key] == plain
    # the command line still wins over a tuned value
    assert compose_config([f"algo={algo}", f"env={env}", f"algo.{key}=0.03"]).algo[key] == 0.03


def test_sigmoid_std_starts_at_harls_value_and_never_exceeds_its_bound() -> None:
    actor = GaussianActor(5, 2, [8], init_std=0.5, final_gain=0.01, std_mode="sigmoid")
    assert torch.allclose(actor.log_std.exp(), torch.full((2,), 0.5 / (1 + math.exp(-1.0))))
    with torch.no_grad():
        actor.std_param.fill_(1e4)
    assert (actor.log_std.exp() <= 0.5).all() and torch.isfinite(actor.log_std).all()
    plain = GaussianActor(5, 2, [8], init_std=0.5, final_gain=0.01)
    with torch.no_grad():
        plain.std_param.fill_(3.0)
    assert (plain.log_std.exp() > 20).all()  # exp(log_std): unbounded


def test_affine_actions_are_charged_their_control_cost_and_clipped_ones_are_not() -> None:
    # HalfCheetah's actuators range over [-1, 1]: actions 1 and 3 drive the physics identically, and only
    # the affine map charges the larger one its cost, 0.1 * (3^2 - 1^2) per actuator, as gymnasium does.
    rewards = {}
    for action_map in ("clip", "affine"):
        for value in (1.0, 3.0):
            venv = make_vec_env("HalfCheetah-6x1", n_envs=1, seed=3, action_map=action_map)
            venv.reset()
            step = venv.step([np.full((1, 1), value, np.float32)] * 6)
            rewards[action_map, value] = (step.reward[0], step.state[0].copy())
    for action_map in ("clip", "affine"):
        assert np.array_equal(rewards[action_map, 1.0][1], rewards[action_map, 3.0][1])
    assert rewards["clip", 1.0][0] == rewards["clip", 3.0][0]
    extra = rewards["affine", 1.0][0] - rewards["affine", 3.0][0]
    assert extra == pytest.approx(0.1 * 6 * (9.0 - 1.0), rel=1e-5)


def test_affine_map_scales_the_policy_box_onto_humanoids_actuator_range() -> None:
    venv = make_vec_env("Humanoid-17x1", n_envs=1, seed=0, action_map="affine")
    ctrl, charged = venv._controls([np.full((1, 1), 2.0, np.float32)] * 17)
    assert np.allclose(venv.model.actuator_ctrlrange[:, 1], 0.4)
    assert np.allclose(charged, 0.8) and np.allclose(ctrl, 0.4)  # cost on 0.4 * 2, physics clamped at 0.4


def test_standardised_observations_and_state_have_zero_mean_and_unit_std_per_row() -> None:
    cfg = compose_config(["algo=happo", "env=Walker2d-6x1", "train.n_envs=3", "train.rollout_steps=5"])
    venv, _, collector = build(cfg)
    try:
        collector.set_current(*venv.reset())
        for x in (collector.obs.reshape(-1, collector.obs.shape[-1]), collector.state):
            assert torch.allclose(x.mean(-1), torch.zeros(x.shape[0]), atol=1e-6)
            assert torch.allclose(x.std(-1, unbiased=False), torch.ones(x.shape[0]), atol=1e-5)
    finally:
        venv.close()
    # a constant row becomes zeros (HARL's np.std gives nan), also where its mean does not round to it
    for value, width in ((1.0, 4), (0.1, 23), (1.0 / 3.0, 23), (0.7, 23), (1e-5, 3), (0.0, 5)):
        assert np.array_equal(standardize_rows(np.full((2, width), value)), np.zeros((2, width)))


def test_reading_a_config_does_not_import_torch() -> None:
    import subprocess
    import sys

    code = "import sys, madpo.config; madpo.config.compose_config([]); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
