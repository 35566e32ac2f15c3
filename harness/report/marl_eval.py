"""The report's return curves as marl-eval's raw-data JSON (instadeepai/marl-eval, the format BenchMARL and
Mava read): environment -> task -> algorithm -> run -> step_k -> {"step_count", metric: [values]}, plus each
run's "absolute_metrics".

What goes in, since madpo logs evaluations as statistics rather than per-episode returns: each step's
"return" list holds that evaluation's mean return (one value; training-episode means with --metric train),
and "absolute_metrics" holds the run's final score, the last evaluation. An algorithm is a report arm
("madpo sigma=30"), lower-cased and without commas, as marl-eval wants its names.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from harness.report.load import Curve, RunRecord

METRIC = "return"
FILE_NAME = "marl_eval.json"


def environment_of(scenario: str) -> str:
    return "mujoco-dexhands" if scenario.startswith("MuJoCo-ShadowHand") else "mamujoco"


def marl_eval_data(curves: Iterable[Curve], arm: Callable[[RunRecord], str]) -> dict[str, Any]:
    data: dict[str, Any] = {}
    for curve in sorted(curves, key=lambda c: (c.run.scenario, arm(c.run), c.run.seed, c.run.key)):
        run = curve.run
        algorithm = arm(run).lower().replace(",", ";")
        runs = data.setdefault(environment_of(run.scenario), {}).setdefault(run.scenario, {})
        runs = runs.setdefault(algorithm, {})
        name = f"run_{run.seed}"
        k = 1
        while name in runs:  # the same seed of one arm from two sweeps
            k += 1
            name = f"run_{run.seed}_{k}"
        steps: dict[str, Any] = {
            f"step_{i}": {"step_count": int(step), METRIC: [float(value)]}
            for i, (step, value) in enumerate(zip(curve.steps, curve.values, strict=True))
        }
        steps["absolute_metrics"] = {METRIC: [float(curve.values[-1])]}
        runs[name] = steps
    return data


def write_marl_eval(path: Path, curves: Iterable[Curve], arm: Callable[[RunRecord], str]) -> Path:
    path.write_text(json.dumps(marl_eval_data(curves, arm), indent=1) + "\n")
    return path
