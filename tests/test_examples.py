"""The worked examples under examples/ work end to end, each loaded from outside the package through
MADPO_PLUGINS (madpo/plugins.py) in a fresh `madpo` process, as a user would run them:

- examples/new_algorithm/: `algo=happo_mclip` trains a smoke budget and its clipped factor is what the
  agents' objectives used;
- examples/new_scenario/: `env=ArmReach-2x1` is listed by `madpo envs`, observes what it declares (shapes,
  types, resets, a checkpoint continues bit for bit) and trains a smoke budget;
- examples/pettingzoo_task/: a PettingZoo env named as a task keeps its name from sweep to report.

Each runs in its own process, so the registrations never reach this one.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from madpo_process import REPO, run_madpo

from harness.runlog import read_run
from madpo import metrics as M
from madpo.plugins import ENV_VAR
from madpo.sink import TOPIC_ITERATION

NEW_ALGORITHM = REPO / "examples" / "new_algorithm" / "happo_mclip.py"
NEW_SCENARIO = REPO / "examples" / "new_scenario" / "arm_reach.py"
PETTINGZOO_TASK = REPO / "examples" / "pettingzoo_task" / "multiwalker.py"


def with_plugins(*paths: Path) -> dict[str, str]:
    return {**os.environ, ENV_VAR: os.pathsep.join(str(p) for p in paths)}


def trained_iterations(run_dir: Path) -> list[dict]:
    """The run's iteration records, after checking each has finite losses."""
    records = read_run(run_dir / "run.mcap", topics=[TOPIC_ITERATION]).records[TOPIC_ITERATION]
    for record in records:
        for key in (M.LOSS_POLICY, M.LOSS_VALUE, M.GRAD_NORM_ACTOR, M.GRAD_NORM_CRITIC):
            assert math.isfinite(record[key]), (record[M.ITERATION], key, record[key])
    return records


def test_a_new_algorithm_trains_through_the_public_registry(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    args = ["train", "algo=happo_mclip", "env=HalfCheetah-6x1", "budget=smoke", "algo.factor_clip=0.05"]
    done = run_madpo([*args, "--run-dir", str(run_dir)], env=with_plugins(NEW_ALGORITHM))
    assert done.returncode == 0, done.stderr
    records = trained_iterations(run_dir)
    assert [r[M.ITERATION] for r in records] == [0, 1, 2, 3, 4]  # smoke: 20000 steps of 20 x 200
    # The last agent's weight is the preceding agents' factor after the clip to [0.95, 1.05].
    assert all(0.95 <= r[M.FACTOR_MEAN] <= 1.05 for r in records)
    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert config["algo"] == {
        "name": "happo_mclip",
        "order": "random",
        "entropy_coef": 0.0,
        "factor_clip": 0.05,
    }
    # Without the plugin the name is unknown, with the usual one-line error.
    refused = run_madpo([*args, "--run-dir", str(tmp_path / "refused")], env=with_plugins())
    assert refused.returncode == 2 and "unknown algorithm 'happo_mclip'" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1


# Builds ArmReach-2x1 as the trainer does and checks every step against the dims the module declares.
SHAPES = """
import json, sys
import numpy as np
from madpo.envs import make_vec_env
from madpo.envs.catalog import family_of
module = sys.modules[family_of("ArmReach-2x1").factory.__module__]
found = {}
for mode in ("global", "local"):
    venv = make_vec_env("ArmReach-2x1", n_envs=3, obs_mode=mode, seed=4, max_episode_steps=30)
    rng = np.random.default_rng(0)
    actions = [[rng.uniform(-1.5, 1.5, (3, 1)) for _ in range(2)] for _ in range(70)]
    obs, state = venv.reset()
    shapes = [[list(o.shape) for o in obs] + [list(state.shape)]]
    ended = 0
    for t, act in enumerate(actions):
        if t == 40:
            saved = venv.get_state()
        step = venv.step(act)
        assert all(o.dtype == np.float32 and np.isfinite(o).all() for o in [*step.obs, step.state])
        assert step.reward.shape == (3,) and np.isfinite(step.reward).all()
        shapes.append([list(o.shape) for o in step.obs] + [list(step.state.shape)])
        ended += len(step.episodes)
    # a checkpoint taken at step 40 continues as the run did
    again = make_vec_env("ArmReach-2x1", n_envs=3, obs_mode=mode, seed=99, max_episode_steps=30)
    again.set_state(saved)
    for act in actions[40:]:
        first = again.step(act)
    assert all(np.array_equal(a, b) for a, b in zip([*first.obs, first.state], [*step.obs, step.state]))
    found[mode] = {"dims": venv.obs_dims, "declared": module.OBS_DIMS[mode], "state": venv.state_dim,
                   "declared_state": module.STATE_DIM, "shapes": sorted(set(map(json.dumps, shapes))),
                   "episodes": ended}
print(json.dumps(found))
"""


def test_a_new_scenario_observes_what_it_declares_and_trains(tmp_path: Path) -> None:
    env = with_plugins(NEW_SCENARIO)
    probe = subprocess.run(
        [sys.executable, "-c", SHAPES], cwd=REPO, env=env, capture_output=True, text=True, timeout=300
    )
    assert probe.returncode == 0, probe.stderr
    found = json.loads(probe.stdout.strip().splitlines()[-1])
    for mode, per_agent in (("global", 12), ("local", 7)):
        row = found[mode]
        assert row["dims"] == row["declared"] == [per_agent, per_agent]
        assert row["state"] == row["declared_state"] == 10
        assert row["shapes"] == [json.dumps([[3, per_agent], [3, per_agent], [3, 10]])]  # every step
        assert row["episodes"] == 2 * 3  # 70 steps of 30-step episodes in 3 copies

    listed = run_madpo(["envs"], env={**env, "COLUMNS": "200"})
    assert listed.returncode == 0, listed.stderr
    row = next(line for line in listed.stdout.splitlines() if line.startswith("ArmReach-2x1 "))
    assert row.split() == ["ArmReach-2x1", "2", "1", "12", "7", "10", "arm-reach", "yes"]

    run_dir = tmp_path / "run"
    relative = {**os.environ, ENV_VAR: str(NEW_SCENARIO.relative_to(REPO))}  # as typed in the repository
    done = run_madpo(["train", "env=ArmReach-2x1", "budget=smoke", "--run-dir", str(run_dir)], env=relative)
    assert done.returncode == 0, done.stderr
    records = trained_iterations(run_dir)
    assert len(records) == 10  # smoke: 20000 steps of 20 x 100
    assert all(math.isfinite(r[M.EPISODE_RETURN]) for r in records)
    assert yaml.safe_load((run_dir / "config.yaml").read_text())["env"]["name"] == "ArmReach-2x1"

    # The run records its plugin, path made absolute, so eval finds the scenario with the variable unset.
    assert json.loads((run_dir / "plugins.json").read_text())[ENV_VAR] == [str(NEW_SCENARIO)]
    unset = {k: v for k, v in os.environ.items() if k != ENV_VAR}
    played = run_madpo(["eval", str(run_dir), "--episodes", "1"], env=unset)
    assert played.returncode == 0, played.stderr
    lines = played.stdout.splitlines()
    assert lines[0] == f"plugins: {NEW_SCENARIO} (recorded by the run; set {ENV_VAR} to choose others)"
    assert lines[-1].startswith("mean return ") and lines[-1].endswith(" over 1 episodes")
    # Without the record the scenario is unknown, and a damaged record is one line naming it.
    (run_dir / "plugins.json").rename(tmp_path / "kept.json")
    unknown = run_madpo(["eval", str(run_dir), "--episodes", "1"], env=unset)
    assert unknown.returncode == 2 and "'ArmReach-2x1' is not known here" in unknown.stderr
    (run_dir / "plugins.json").write_text('{"MADPO_PLUGINS": "not a list"}')
    damaged = run_madpo(["eval", str(run_dir), "--episodes", "1"], env=unset)
    assert damaged.returncode == 2 and damaged.stderr.strip().splitlines() == [
        f"madpo: error: {run_dir / 'plugins.json'}: {ENV_VAR} is not a list of entries; delete it and set "
        "it by hand"
    ]


def test_a_plugin_that_cannot_be_imported_stops_every_command_with_one_line(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.py"
    for args in (["envs"], ["train", "budget=smoke", "--run-dir", str(tmp_path / "run")]):
        done = run_madpo(args, env=with_plugins(missing))
        assert done.returncode == 2, done.stderr
        assert done.stderr.strip() == (
            f"madpo: error: {ENV_VAR}: cannot import plugin {str(missing)!r} "
            f"(FileNotFoundError: no such file {missing})"
        )


def test_a_named_pettingzoo_task_has_its_own_name_from_sweep_to_report(tmp_path: Path) -> None:
    """examples/pettingzoo_task/: a PettingZoo env registered as Multiwalker-2x4 is that scenario in its
    cell ids, its measured random return and its report, normalised by a reference file of the user's."""
    pytest.importorskip("Box2D", reason="PettingZoo's SISL envs need pettingzoo[sisl]")
    plugin = with_plugins(PETTINGZOO_TASK)
    sweep = tmp_path / "pz.yaml"
    sweep.write_text(
        "name: pz\nbudget: smoke\nalgorithms: [happo]\nscenarios: [Multiwalker-2x4]\nseeds: 1\n"
        "overrides: {train.n_envs: 2, train.rollout_steps: 100, budget.total_steps: 400, eval.episodes: 1}\n"
        "executor: {workers: 1}\n"
    )
    results = tmp_path / "results"
    swept = run_madpo(["sweep", str(sweep), "--results-dir", str(results)], env=plugin)
    assert swept.returncode == 0, swept.stderr
    [cell] = [p.name for p in (results / "pz").iterdir() if p.is_dir()]
    assert cell.startswith("happo_Multiwalker-2x4_s1_")

    scores = tmp_path / "scores.json"
    measure = [sys.executable, str(REPO / "benchmarks" / "measure_reference_scores.py"), "--episodes", "2"]
    measured = subprocess.run(
        [*measure, "--file", str(scores), "Multiwalker-2x4"], env=plugin, capture_output=True, text=True
    )
    assert measured.returncode == 0, measured.stderr
    data = json.loads(scores.read_text())
    entry = data["scenarios"]["Multiwalker-2x4"]
    assert entry["random_episodes"] == 2 and math.isfinite(entry["random_return"])
    assert "pettingzoo" in data["random_measured"]["versions"]
    # The generic scenario builds whatever a run names: there is nothing to measure, and nothing is written.
    generic = subprocess.run(
        [*measure, "--file", str(scores), "pettingzoo"], env=plugin, capture_output=True, text=True
    )
    assert generic.returncode == 1 and "what it builds is set per run" in generic.stderr
    assert json.loads(scores.read_text()) == data

    entry["reference_return"] = entry["random_return"] + 100.0  # by hand, as the package's file is
    scores.write_text(json.dumps(data))
    report = ["report", "pz", "--results-dir", str(results), "--reports-dir", str(tmp_path / "reports")]
    reported = run_madpo([*report, "--reference-scores", str(scores)], env=plugin)
    assert reported.returncode == 0, reported.stderr
    table = (tmp_path / "reports" / "pz" / "table_final_returns.md").read_text()
    assert "Multiwalker-2x4" in table
    assert f"reference_scores.json v1, and {scores}" in (tmp_path / "reports" / "pz" / "index.md").read_text()
    for extra, expected in (
        (["--reference-scores", str(tmp_path / "none.json")], "none.json: cannot read reference scores"),
        (["--reference-scores", str(scores), "--normalize", "minmax"], "only --normalize reference reads it"),
    ):
        bad = run_madpo([*report, *extra], env=plugin)
        assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
        assert expected in bad.stderr
    # The package's file has no such scenario: one line saying so and how to proceed.
    refused = run_madpo(report, env=plugin)
    assert refused.returncode == 2
    assert "no reference scores for scenario 'Multiwalker-2x4'" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1
