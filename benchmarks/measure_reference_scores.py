"""Measure each scenario's random-policy return and write it into harness/reference_scores.json.

Uniform random actions in each agent's action bounds, through the project's own vector env
(madpo.envs.make_vec_env, the environment training sees), for --episodes complete episodes of up to
the scenario's configured episode length. Only the "random_*" fields are rewritten; the reference
returns and their sources are edited by hand (see the file's "reference" note).

    python benchmarks/measure_reference_scores.py [--episodes 20] [--seed 0] [--file F] [SCENARIO ...]

Without --file it measures the package's own scenarios into harness/reference_scores.json (a plugin's
only when named). With --file, a file of your own that `madpo report --reference-scores F` reads on top
of the package's (created when absent), and by default the scenarios the plugins in MADPO_PLUGINS add.
The generic `pettingzoo` scenario cannot be measured: what it builds is set per run (env.factory); name a
PettingZoo task with madpo.envs.catalog.pettingzoo_task to give it scores (examples/pettingzoo_task/).
Every name, option and the file are checked before anything is measured, and the file is replaced whole.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import os
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from harness.report.normalize import REFERENCE_FILE
from harness.runstate import temp_file_for
from madpo.config import ConfigError, compose_config
from madpo.envs import make_vec_env
from madpo.envs.catalog import ScenarioError, built_in_scenarios, check_scenario, runnable_scenarios
from madpo.envs.pettingzoo import SCENARIO as GENERIC_PETTINGZOO

PACKAGES = ("mujoco", "gymnasium", "gymnasium-robotics", "pettingzoo")  # the versions the file records


def installed_versions() -> dict[str, str]:
    """The versions of PACKAGES that are installed (pettingzoo is optional)."""
    found = {}
    for package in PACKAGES:
        with contextlib.suppress(metadata.PackageNotFoundError):
            found[package] = metadata.version(package)
    return found


def random_returns(scenario: str, env: Any, episodes: int, seed: int, n_envs: int = 10) -> np.ndarray:
    """Returns of the first `episodes` episodes finished by uniform random actions, with the episode
    length training uses; `env` is the scenario's composed env config group (env.max_episode_steps, and
    what a configured family such as a PettingZoo task builds)."""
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


def fail(message: str) -> NoReturn:
    sys.exit(f"measure_reference_scores: {message}")


def read_file(path: Path) -> dict:
    """The reference file as it is (a new one when absent); one line and exit for one that is unusable."""
    if not path.exists():
        return {"version": 1, "scenarios": {}}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        fail(f"{path}: unreadable ({' '.join(str(exc).split())}); nothing measured")
    if not isinstance(data, dict) or not isinstance(data.get("scenarios"), dict):
        fail(f"{path}: expected an object with a 'scenarios' mapping; nothing measured")
    bad = [name for name, entry in data["scenarios"].items() if not isinstance(entry, dict)]
    if bad:
        fail(f"{path}: the entries of {', '.join(bad)} are not objects; nothing measured")
    return data


def write_file(path: Path, data: dict) -> None:
    """Replace the file whole (a temporary file beside it, synced, then renamed): never half-written."""
    # An existing file keeps its mode, a new one is 0644 whatever the umask left the temporary file.
    mode = path.stat().st_mode & 0o777 if path.exists() else 0o644
    with temp_file_for(path, "w") as (handle, partial):
        os.fchmod(handle.fileno(), mode)
        handle.write(json.dumps(data, indent=2) + "\n")
        handle.flush()
        os.fsync(handle.fileno())
        os.replace(partial, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "scenarios",
        nargs="*",
        help="default: the package's scenarios into its own file; with --file, the plugins' scenarios",
    )
    parser.add_argument("--episodes", type=int, default=20, help="at least 2 (the file keeps their spread)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--file", type=Path, default=REFERENCE_FILE, help="the reference file to update (created when absent)"
    )
    args = parser.parse_args()
    if args.episodes < 2:
        parser.error(f"--episodes must be at least 2, got {args.episodes}")
    if args.seed < 0:
        parser.error(f"--seed must be at least 0, got {args.seed}")
    path = args.file.resolve()  # a link's target is the file updated
    if not path.parent.is_dir() or not os.access(path.parent, os.W_OK):
        fail(f"{args.file}: its directory {path.parent} does not exist or is not writable; nothing measured")
    data = read_file(path)
    built_in = [s for s in built_in_scenarios() if s != GENERIC_PETTINGZOO]
    if args.scenarios:
        scenarios = list(dict.fromkeys(args.scenarios))
    elif path == REFERENCE_FILE.resolve():
        scenarios = built_in  # a plugin's scenarios go in the package's file only when named
    else:
        scenarios = [s for s in runnable_scenarios() if s not in built_in and s != GENERIC_PETTINGZOO]
        if not scenarios:
            fail(f"no plugin scenario to measure into {args.file} (set MADPO_PLUGINS, or name the scenarios)")
    envs = {}
    for scenario in scenarios:  # every name checked before anything is measured
        if scenario == GENERIC_PETTINGZOO:
            fail(
                f"{scenario}: what it builds is set per run (env.factory); name a PettingZoo task with "
                "pettingzoo_task (examples/pettingzoo_task) to measure it; nothing measured"
            )
        try:
            check_scenario(scenario)
            envs[scenario] = compose_config([f"env={scenario}"]).env
        except (ConfigError, ScenarioError, ValueError) as exc:
            fail(f"{exc}; nothing measured")
    versions = installed_versions()
    for scenario in scenarios:
        started = time.perf_counter()
        try:
            returns = random_returns(scenario, envs[scenario], args.episodes, args.seed)
        except (ScenarioError, ValueError) as exc:
            fail(f"{scenario}: {exc}; {args.file} not changed")
        data["scenarios"].setdefault(scenario, {}).update(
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
        "scenarios": scenarios,  # the ones this date and these versions are of
    }
    write_file(path, data)


if __name__ == "__main__":
    main()
