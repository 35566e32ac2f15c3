"""Measure each scenario's random-policy return and write it into harness/reference_scores.json.

Uniform random actions in each agent's action bounds, through the project's own vector env
(madpo.envs.make_vec_env, the environment training sees), for --episodes complete episodes of up to
the scenario's configured episode length. Only the "random_*" fields are rewritten; the reference
returns and their sources are edited by hand (see the file's "reference" note).

    python benchmarks/measure_reference_scores.py [--episodes 20] [--seed 0] [--file F] [SCENARIO ...]

A plugin's scenarios are measured like the built-in ones (set MADPO_PLUGINS), into the package's file or,
with --file, one of your own that `madpo report --reference-scores F` reads (created when absent). The
generic `pettingzoo` scenario is left out: what it builds is set per run (env.factory); name a PettingZoo
task with madpo.envs.pettingzoo.pettingzoo_task to give it scores (examples/pettingzoo_task/).
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np

from harness.report.normalize import REFERENCE_FILE
from madpo.config import compose_config
from madpo.envs import make_vec_env
from madpo.envs.catalog import ScenarioError, runnable_scenarios
from madpo.envs.pettingzoo import SCENARIO as GENERIC_PETTINGZOO

PACKAGES = ("mujoco", "gymnasium", "gymnasium-robotics", "pettingzoo")  # the versions the file records


def _installed(package: str) -> bool:
    try:
        metadata.version(package)
    except metadata.PackageNotFoundError:
        return False
    return True


def random_returns(scenario: str, episodes: int, seed: int, n_envs: int = 10) -> np.ndarray:
    """Returns of the first `episodes` episodes finished by uniform random actions, with the episode
    length training uses (the scenario's env.max_episode_steps)."""
    env = compose_config([f"env={scenario}"]).env
    venv = make_vec_env(
        scenario, n_envs=n_envs, seed=seed, max_episode_steps=env.max_episode_steps, env_config=env
    )
    rng = np.random.default_rng(seed)
    finished: list[float] = []
    try:
        venv.reset()
        while len(finished) < episodes:
            actions = [
                rng.uniform(lo, hi, size=(n_envs, len(lo)))
                for lo, hi in zip(venv.act_low, venv.act_high, strict=True)
            ]
            step = venv.step(actions)
            finished.extend(ret for _, ret, _ in step.episodes)
    finally:
        venv.close()
    return np.array(finished[:episodes])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", help="default: every runnable scenario")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--file", type=Path, default=REFERENCE_FILE, help="the reference file to update (created when absent)"
    )
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    if args.file.exists():
        try:
            data = json.loads(args.file.read_text())
        except ValueError as exc:
            sys.exit(f"measure_reference_scores: {args.file}: not readable JSON ({exc}); nothing written")
        if not isinstance(data, dict) or not isinstance(data.get("scenarios"), dict):
            sys.exit(f"measure_reference_scores: {args.file}: expected an object with a 'scenarios' mapping")
    else:
        data = {"version": 1, "scenarios": {}}
    versions = {p: metadata.version(p) for p in PACKAGES if _installed(p)}
    scenarios = args.scenarios or [s for s in runnable_scenarios() if s != GENERIC_PETTINGZOO]
    for scenario in scenarios:
        started = time.perf_counter()
        try:
            returns = random_returns(scenario, args.episodes, args.seed)
        except ScenarioError as exc:
            sys.exit(f"measure_reference_scores: {exc}; {args.file} not changed")
        entry = data["scenarios"].setdefault(scenario, {})
        entry.update(
            random_return=round(float(returns.mean()), 2),
            random_return_std=round(float(returns.std(ddof=1)), 2),
            random_episodes=int(returns.size),
            random_seed=args.seed,
        )
        print(
            f"{scenario}: {returns.mean():.1f} +- {returns.std(ddof=1):.1f} over {returns.size} episodes "
            f"({time.perf_counter() - started:.0f} s)"
        )
    data["random_measured"] = {
        "script": "benchmarks/measure_reference_scores.py",
        "date": datetime.date.today().isoformat(),
        "versions": versions,
    }
    partial = args.file.with_name(args.file.name + ".partial")  # replaced whole: never half-written
    partial.write_text(json.dumps(data, indent=2) + "\n")
    partial.replace(args.file)


if __name__ == "__main__":
    main()
