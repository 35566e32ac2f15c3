"""Deterministic evaluation: mean actions on copies of their own, on schedule, without touching training."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
import torch
from fake_vec_env import make_fake_vec_env

import madpo.envs
from madpo import metrics as M
from madpo.config import ConfigError, compose_config
from madpo.evaluate import Evaluator, eval_seed, is_due
from madpo.sink import TOPIC_EPISODE, TOPIC_EVAL, TOPIC_ITERATION, MemorySink
from madpo.train import build, train_run

TINY = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=600"]


class Crash(Exception):
    pass


@pytest.fixture
def fake_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)


def without_timing(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in M.TIMING_FIELDS} for r in records]


def test_the_schedule_is_every_interval_iterations_and_the_last() -> None:
    cfg = compose_config(["eval.interval=3"])
    assert [i for i in range(8) if is_due(cfg, i, 8)] == [0, 3, 6, 7]
    off = compose_config(["eval.interval=0"])
    assert not any(is_due(off, i, 8) for i in range(8))


def test_harl_settings_on_the_paper_budget_and_smaller_ones_below() -> None:
    paper = compose_config(["budget=paper"])
    assert (paper.eval.interval, paper.eval.episodes, paper.eval.n_envs) == (25, 20, 10)
    assert compose_config(["budget=smoke"]).eval.episodes < 20


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("eval.interval=-1", r"eval\.interval=-1: must be an integer >= 0"),
        ("eval.episodes=0", r"eval\.episodes=0: must be an integer >= 1"),
        ("eval.n_envs=2.5", r"eval\.n_envs=2\.5: must be an integer >= 1"),
    ],
)
def test_bad_eval_settings_are_refused(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        compose_config([override])


def test_evaluation_seeds_are_apart_from_training_and_from_each_other() -> None:
    seeds = {eval_seed(run_seed, it) for run_seed in (1, 2, 3) for it in range(100)}
    assert len(seeds) == 300
    assert not seeds & set(range(1000))  # the small seeds sweeps give training


def test_each_copy_plays_its_share_with_the_mean_action(fake_env: None, monkeypatch) -> None:
    cfg = compose_config(["algo=happo", *TINY, "eval.episodes=5", "eval.n_envs=2"])
    venv, algo, _ = build(cfg)
    venv.close()
    evaluator = Evaluator(cfg)
    assert evaluator.venv.n_envs == 2 and evaluator.quota == [3, 2]
    sent = []
    step = evaluator.venv.step
    monkeypatch.setattr(evaluator.venv, "step", lambda actions: sent.append(actions) or step(actions))
    first = evaluator.evaluate(algo.actors, 3)
    assert len(first.returns) == len(first.lengths) == 5
    # the first actions sent are the actors' means at the first observations of a reset with that seed
    fresh = Evaluator(cfg)
    fresh.current.set_current(*fresh.venv.reset(seed=eval_seed(cfg.seed, 3)))
    with torch.no_grad():
        for i, actor in enumerate(algo.actors):
            np.testing.assert_allclose(sent[0][i], actor(fresh.current.obs[i]).numpy(), rtol=1e-5, atol=1e-6)
    fresh.close()
    # the same policies and iteration give the same episodes; another iteration other start states
    assert evaluator.evaluate(algo.actors, 3) == first
    assert evaluator.evaluate(algo.actors, 4) != first
    evaluator.close()


def test_evaluation_records_follow_the_schedule_and_leave_training_unchanged(
    tmp_path: Path, fake_env: None
) -> None:
    evaluated, plain = MemorySink(), MemorySink()
    train_run(compose_config(["algo=madpo", *TINY, "eval.interval=2"]), tmp_path / "a", evaluated)
    train_run(compose_config(["algo=madpo", *TINY, "eval.interval=0"]), tmp_path / "b", plain)
    assert TOPIC_EVAL not in plain.records
    records = evaluated.records[TOPIC_EVAL]
    assert [r[M.ITERATION] for r in records] == [0, 2, 4, 5]
    assert [r[M.ENV_STEPS] for r in records] == [100, 300, 500, 600]
    for r in records:
        assert r[M.EVAL_EPISODES] == 2
        assert r[M.EVAL_RETURN_MIN] <= r[M.EVAL_RETURN] <= r[M.EVAL_RETURN_MAX]
        assert r[M.EVAL_TIME] > 0
    iterations = evaluated.records[TOPIC_ITERATION]
    assert without_timing(iterations) == without_timing(plain.records[TOPIC_ITERATION])
    assert evaluated.records[TOPIC_EPISODE] == plain.records[TOPIC_EPISODE]


def test_a_crash_during_an_evaluation_resumes_to_the_uninterrupted_log(
    tmp_path: Path, fake_env: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = compose_config(["algo=happo", *TINY, "log.checkpoint_every=2", "eval.interval=2"])
    whole = MemorySink()
    train_run(cfg, tmp_path / "whole", whole)
    evaluate = Evaluator.evaluate

    def crash_in_the_evaluation_after_iteration_4(self, actors, iteration):
        if iteration == 4:  # iterations 0..3 checkpointed; 4 logged, then its evaluation breaks off
            step, calls = self.venv.step, itertools.count()

            def step_then_crash(actions):
                if next(calls) == 7:
                    raise Crash
                return step(actions)

            self.venv.step = step_then_crash
        return evaluate(self, actors, iteration)

    monkeypatch.setattr(Evaluator, "evaluate", crash_in_the_evaluation_after_iteration_4)
    sink = MemorySink()
    with pytest.raises(Crash):
        train_run(cfg, tmp_path / "broken", sink)
    monkeypatch.setattr(Evaluator, "evaluate", evaluate)
    assert train_run(cfg, tmp_path / "broken", sink)["resumed_from"] == 4
    assert without_timing(sink.records[TOPIC_EVAL]) == without_timing(whole.records[TOPIC_EVAL])
    assert without_timing(sink.records[TOPIC_ITERATION]) == without_timing(whole.records[TOPIC_ITERATION])


def test_an_evaluation_can_be_switched_on_when_a_run_is_resumed(tmp_path: Path, fake_env: None) -> None:
    """eval.* changes no training computation, so like budget.* and log.* it may change on resume."""
    sink = MemorySink()
    train_run(compose_config(["algo=happo", *TINY, "eval.interval=0"]), tmp_path, sink)
    longer = compose_config(["algo=happo", *TINY[:-1], "budget.total_steps=800", "eval.interval=1"])
    train_run(longer, tmp_path, sink)
    assert [r[M.ITERATION] for r in sink.records[TOPIC_EVAL]] == [6, 7]
