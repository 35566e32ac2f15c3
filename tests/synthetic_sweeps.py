"""Synthetic sweeps written as real run directories (state.json, config.yaml, run.mcap through
McapSink), for the report's tests and `make bench-report` (benchmarks/bench_report.py).

Each run's return rises from the scenario's random return towards a share (`skill`) of its reference
return, with seeded noise, so different algorithms differ in a known direction.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from harness.report.normalize import load_reference_scores
from harness.runstate import CONFIG_FILE, LOG_FILE, STATE_FILE
from madpo import metrics
from madpo.sink import TOPIC_EPISODE, TOPIC_EVAL, TOPIC_ITERATION

STEPS_PER_ITERATION = 4000  # the paper's batch: 20 envs x 200 steps
SKILL = {"madpo": 0.8, "happo": 0.6, "hatrpo": 0.55, "mappo": 0.5, "a2po": 0.58}
STEPS_PER_SECOND = {"madpo": 900.0, "happo": 1000.0, "hatrpo": 850.0, "mappo": 1100.0, "a2po": 980.0}
MADPO_DEFAULTS = {"algo.incentive": "cs", "algo.lam": 0.5, "algo.sigma": 1000.0, "algo.order": "random"}


def write_run(
    sweep_dir: Path,
    algo: str,
    scenario: str,
    seed: int,
    iterations: int,
    overrides: dict[str, Any] | None = None,
    skill: float | None = None,
    status: str = "done",
    budget_iterations: int | None = None,
    close: bool = True,
    flush_every: int = 0,
    eval_interval: int = 5,
) -> Path:
    """One cell directory with `iterations` iteration records and one episode record per iteration, and
    an evaluation record every `eval_interval` iterations and after the last (0: none), as the trainer.

    `flush_every` k > 0 flushes the log every k iterations (as the trainer does each iteration), so a
    truncated file keeps its earlier chunks; `close=False` leaves it without a footer, like a crash."""
    from harness.runlog import McapSink

    overrides = dict(overrides or {})
    suffix = "".join(f"_{k.split('.')[-1]}{v}" for k, v in sorted(overrides.items()))
    cell = f"{algo}_{scenario}_s{seed}{suffix}"
    cell_dir = sweep_dir / cell
    cell_dir.mkdir(parents=True, exist_ok=True)
    scores = load_reference_scores()["scenarios"][scenario]
    low, high = float(scores["random_return"]), float(scores["reference_return"])
    rng = np.random.default_rng(
        zlib.crc32(f"{algo}/{scenario}/{seed}/{suffix}".encode())
    )  # same data every time
    share = (SKILL.get(algo, 0.5) if skill is None else skill) + rng.normal(0, 0.08)  # seed-to-seed spread
    budget = (budget_iterations or iterations) * STEPS_PER_ITERATION
    params = {**MADPO_DEFAULTS, **overrides} if algo == "madpo" else {"algo.order": "random", **overrides}
    config = {
        "algo": {"name": algo, **{k.split(".", 1)[1]: v for k, v in params.items()}},
        "env": {"name": scenario},
        "seed": seed,
        "budget": {"name": "synthetic", "total_steps": budget},
    }
    config_yaml = yaml.safe_dump(config, sort_keys=True)
    (cell_dir / CONFIG_FILE).write_text(config_yaml)
    state = {
        "cell_id": cell,
        "sweep": sweep_dir.name,
        "algo": algo,
        "env": scenario,
        "seed": seed,
        "overrides": overrides,
        "status": status,
        "attempts": 1,
        "error_tail": None,
    }
    (cell_dir / STATE_FILE).write_text(json.dumps(state))
    sink = McapSink(cell_dir / LOG_FILE)
    sink.set_metadata("config", {"yaml": config_yaml})
    sink.set_metadata(
        "cell",
        {
            "sweep": sweep_dir.name,
            "cell_id": cell,
            "algo": algo,
            "env": scenario,
            "seed": str(seed),
            "overrides": json.dumps(overrides),
        },
    )
    sink.begin(0)
    rate = STEPS_PER_SECOND.get(algo, 1000.0)
    progress = np.arange(1, iterations + 1) * STEPS_PER_ITERATION / budget
    returns = (
        low
        + (high - low) * share * (1.0 - np.exp(-4.0 * progress))
        + rng.normal(0, 0.05, iterations) * (high - low)
    )
    for k in range(iterations):
        steps = (k + 1) * STEPS_PER_ITERATION
        ret = float(returns[k])
        sink.write(
            TOPIC_ITERATION,
            {
                metrics.ITERATION: k,
                metrics.ENV_STEPS: steps,
                metrics.WALL_TIME: steps / rate,
                metrics.CPU_TIME: steps / rate,
                metrics.STEPS_PER_S: rate * (1 + rng.normal(0, 0.02)),
                metrics.EPISODE_RETURN: ret,
                metrics.EPISODE_LENGTH: 1000.0,
                metrics.LOSS_POLICY: float(rng.normal()),
                metrics.LOSS_VALUE: float(rng.random()),
                metrics.ENTROPY: 1.0 - progress[k],
            },
        )
        sink.write(
            TOPIC_EPISODE,
            {metrics.ITERATION: k, metrics.ENV_STEPS: steps, metrics.RETURN: ret, metrics.LENGTH: 1000},
        )
        if eval_interval and (k % eval_interval == 0 or k + 1 == iterations):
            # deterministic evaluation: the curve itself, less noisy than the training episodes
            mean = float(returns[k] + rng.normal(0, 0.02) * (high - low))
            sink.write(
                TOPIC_EVAL,
                {
                    metrics.ITERATION: k,
                    metrics.ENV_STEPS: steps,
                    metrics.EVAL_RETURN: mean,
                    metrics.EVAL_EPISODES: 20,
                    metrics.EVAL_LENGTH: 1000.0,
                },
            )
        if flush_every and (k + 1) % flush_every == 0:
            sink.flush()
    if close:
        sink.close()
    else:
        sink.flush()
    return cell_dir


def write_sweep(
    results_dir: Path,
    sweep: str,
    algos: Iterable[str],
    scenarios: Iterable[str],
    seeds: Iterable[int],
    iterations: int,
) -> list[Path]:
    sweep_dir = Path(results_dir) / sweep
    sweep_dir.mkdir(parents=True, exist_ok=True)
    return [
        write_run(sweep_dir, algo, scenario, seed, iterations)
        for algo in algos
        for scenario in scenarios
        for seed in seeds
    ]
