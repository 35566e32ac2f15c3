"""The report's return curves as marl-eval's raw-data JSON (instadeepai/marl-eval, the format BenchMARL and
Mava read): environment -> task -> algorithm -> run -> step_k -> {"step_count", metric: [values]}, plus each
run's "absolute_metrics".

marl-eval reads the step and run names of one algorithm and looks them up in every other, so the export is
balanced: finished runs only (a run that stopped early is left out), the same number of runs of every arm on
every task (else a one-line error), and every curve resampled onto one grid of steps per task with as many
points as the sparsest curve has evaluations. madpo logs evaluations as statistics, not per-episode returns,
so each step's "return" list holds that evaluation's mean return (training-episode means with --metric
train), and "absolute_metrics" holds the run's final score. An algorithm is a report arm ("madpo σ=30"),
lower-cased and without commas, as marl-eval wants its names.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from harness.report.curves import Curve, align
from harness.report.runs import RunRecord

METRIC = "return"
FILE_NAME = "marl_eval.json"


class MarlEvalError(ValueError):
    """The curves cannot be written in marl-eval's balanced layout; the message is one line."""


def environment_of(scenario: str) -> str:
    return "mujoco-dexhands" if scenario.startswith("MuJoCo-ShadowHand") else "mamujoco"


def marl_eval_data(
    curves: Iterable[Curve],
    arm: Callable[[RunRecord], str],
    final: Callable[[Curve], float],
) -> dict[str, Any]:
    """`final(curve)` is a run's final score, NaN for a run that stopped early (left out)."""
    groups: dict[tuple[str, str], list[Curve]] = {}
    for curve in curves:
        if np.isfinite(final(curve)):
            key = (curve.run.scenario, arm(curve.run).lower().replace(",", ";"))
            groups.setdefault(key, []).append(curve)
    if not groups:
        raise MarlEvalError("--export marl-eval: no run reached its final step")
    tasks = sorted({t for t, _ in groups})
    arms = sorted({a for _, a in groups})
    counts = {(t, a): len(groups.get((t, a), [])) for t in tasks for a in arms}
    if len(set(counts.values())) > 1:
        shown = "; ".join(f"{a} on {t}: {n}" for (t, a), n in counts.items())
        raise MarlEvalError(
            "--export marl-eval: marl-eval needs the same number of finished runs of every arm on every "
            f"task ({shown})"
        )
    points = min(len(c.steps) for members in groups.values() for c in members)
    data: dict[str, Any] = {}
    for task in tasks:
        members = [c for a in arms for c in groups[(task, a)]]
        grid = np.linspace(max(c.steps[0] for c in members), min(c.last_step for c in members), points)
        for a in arms:
            runs = data.setdefault(environment_of(task), {}).setdefault(task, {}).setdefault(a, {})
            ordered = sorted(groups[(task, a)], key=lambda c: (c.run.seed, c.run.key))
            for n, (curve, values) in enumerate(zip(ordered, align(ordered, grid), strict=True), 1):
                steps: dict[str, Any] = {
                    f"step_{i}": {"step_count": int(round(step)), METRIC: [float(value)]}
                    for i, (step, value) in enumerate(zip(grid, values, strict=True))
                }
                steps["absolute_metrics"] = {METRIC: [float(final(curve))]}
                runs[f"run_{n}"] = steps
    return data


def write_marl_eval(
    path: Path, curves: Iterable[Curve], arm: Callable[[RunRecord], str], final: Callable[[Curve], float]
) -> Path:
    path.write_text(json.dumps(marl_eval_data(curves, arm, final), indent=1) + "\n")
    return path
