"""A config written under an older layout of the Hydra tree is the same run: it upgrades to today's config
(madpo.config.upgrade_resolved), a resumed sweep adopts its cells under today's ids, a checkpoint still
matches its run. The layout changes pinned here: MADPO's lambda and sigma moved from env/<scenario>.yaml
(as env.lam, env.sigma) to paper_table/madpo/<scenario>.yaml; each value has one key (the scenario's
training values only under train, the budget's schedule only under eval and log, no train.activation or
env.suite)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml
from fake_vec_env import make_fake_vec_env
from omegaconf import DictConfig, OmegaConf
from typer.testing import CliRunner

import madpo.config
import madpo.envs
from harness import runstate
from harness import sweep as sweeps
from harness.cli import app
from madpo import checkpoint
from madpo.config import (
    CONF_DIR,
    MOVED_KEYS,
    RETIRED_KEYS,
    ConfigError,
    algorithms,
    budgets,
    compose_config,
    to_yaml,
    upgrade_config,
)
from madpo.envs.catalog import family_of
from madpo.run_files import CHECKPOINT_FILE
from madpo.sink import MemorySink
from madpo.train import TrainingError, train_run

TINY = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=600"]
SWEEP = (
    "name: layout\nbudget: smoke\nalgorithms: [madpo, happo]\nscenarios: [Ant-4x2]\nseeds: [1]\n"
    "overrides: {train.n_envs: 2, train.rollout_steps: 50, budget.total_steps: 300}\n"
)


def older(text: str, lam: float = 0.5, sigma: float = 1000.0) -> str:
    """A config.yaml as the tree wrote it before the move: Ant-4x2's Table 2 values also under env."""
    data = yaml.safe_load(text)
    data["env"]["lam"], data["env"]["sigma"] = lam, sigma
    return to_yaml(OmegaConf.create(data))


def test_the_paper_tables_give_madpo_its_values_and_no_env_carries_them() -> None:
    for env_file in sorted((CONF_DIR / "env").glob("*.yaml")):
        cfg = compose_config(["algo=madpo", f"env={env_file.stem}"])
        table = yaml.safe_load((CONF_DIR / "paper_table" / "madpo" / env_file.name).read_text())
        assert (cfg.algo.lam, cfg.algo.sigma) == (table["lam"], table["sigma"]), env_file.stem
        assert "lam" not in cfg.env and "sigma" not in cfg.env
    assert compose_config(["algo=madpo", "env=Walker2d-6x1"]).algo.sigma == 2000.0  # Table 2
    assert compose_config(["algo=madpo", "env=MuJoCo-ShadowHandPen"]).algo.sigma == 500.0  # Table 4


@pytest.mark.parametrize("env", ["HalfCheetah-6x1", "MuJoCo-ShadowHandPen"])
def test_todays_configs_come_back_from_the_upgrade_unchanged(env: str) -> None:
    for algo in algorithms():
        cfg = compose_config([f"algo={algo}", f"env={env}"])
        assert to_yaml(upgrade_config(OmegaConf.create(to_yaml(cfg)))) == to_yaml(cfg), algo


def test_an_older_config_upgrades_to_todays() -> None:
    today = to_yaml(compose_config(["algo=madpo", "env=Ant-4x2"]))
    assert older(today) != today
    assert to_yaml(upgrade_config(OmegaConf.create(older(today)))) == today


def with_second_names(text: str) -> str:
    """A config.yaml as the tree wrote it before each value had one key: the scenario file's training values
    also under env, the budget file's schedule also under budget (as they were, also where an override set
    train.* or eval.* apart), train.activation and env.suite."""
    data = yaml.safe_load(text)
    name = data["env"]["name"]
    scenario = OmegaConf.to_container(compose_config([f"env={name}"]))["train"]
    schedule = compose_config([f"budget={data['budget']['name']}"])
    for key in ("n_envs", "rollout_steps", "hidden", "actor_lr", "critic_lr", "clip"):
        data["env"][key] = scenario[key]
    data["env"]["suite"] = family_of(name).suite
    data["budget"]["eval_interval"] = schedule.eval.interval
    data["budget"]["eval_episodes"] = schedule.eval.episodes
    data["budget"]["checkpoint_every"] = schedule.log.checkpoint_every
    data["train"]["activation"] = "relu"
    return to_yaml(OmegaConf.create(data))


# What the tree wrote before each value had one key, for happo on Ant-4x2 with train.n_envs=4 and
# eval.interval=3: those two set apart from their second names env.n_envs and budget.eval_interval.
BEFORE_ONE_KEY_OVERRIDES = ["algo=happo", "env=Ant-4x2", "train.n_envs=4", "eval.interval=3"]
BEFORE_ONE_KEY = """\
algo:
  entropy_coef: 0.0
  name: happo
  order: random
budget:
  checkpoint_every: 1
  eval_episodes: 2
  eval_interval: 2
  name: smoke
  total_steps: 20000
env:
  actor_lr: 0.0005
  agent_obsk: 1
  clip: 0.2
  critic_lr: 0.0005
  hidden:
  - 64
  - 64
  max_episode_steps: 1000
  n_envs: 20
  name: Ant-4x2
  obs_mode: global
  paper_steps: 10000000
  rollout_steps: 200
  suite: mamujoco
eval:
  episodes: 2
  interval: 3
  n_envs: 10
log:
  checkpoint_every: 1
  flush_seconds: 2.0
  keep_checkpoints: 5
seed: 1
torch_threads: 1
train:
  action_map: affine
  activation: relu
  actor_lr: 0.0005
  clip: 0.2
  critic_epochs: 5
  critic_lr: 0.0005
  critic_num_minibatches: 1
  final_gain: 0.01
  gae_lambda: 0.95
  gamma: 0.99
  hidden:
  - 64
  - 64
  huber_delta: 10.0
  init_std: 0.5
  layer_norm: true
  max_grad_norm: 10.0
  n_envs: 4
  num_minibatches: 1
  obs_standardize: true
  opti_eps: 1.0e-05
  ppo_epochs: 5
  rollout_steps: 200
  std: sigmoid
  std_x_coef: 1.0
  std_y_coef: 0.5
  value_norm: true
"""


def test_a_config_written_before_each_value_had_one_key_upgrades_to_todays() -> None:
    today = to_yaml(compose_config(BEFORE_ONE_KEY_OVERRIDES))
    assert today != BEFORE_ONE_KEY
    assert to_yaml(upgrade_config(OmegaConf.create(BEFORE_ONE_KEY))) == today
    assert with_second_names(today) == BEFORE_ONE_KEY  # the helper the tests below write older cells with


@pytest.mark.parametrize("algo", ["madpo_released", "a2po"])
def test_older_configs_with_second_names_upgrade_to_todays(algo: str) -> None:
    for env, budget in (("HalfCheetah-6x1", "paper"), ("MuJoCo-ShadowHandPen", "short")):
        today = to_yaml(compose_config([f"algo={algo}", f"env={env}", f"budget={budget}"]))
        assert to_yaml(upgrade_config(OmegaConf.create(with_second_names(today)))) == today, (env, budget)


def test_every_value_has_one_key() -> None:
    """No composed config holds a second name or a key nothing reads."""
    gone = {*MOVED_KEYS, *RETIRED_KEYS}
    for algo in algorithms():
        for env in ("HalfCheetah-6x1", "MuJoCo-ShadowHandOver"):
            for budget in budgets():
                cfg = compose_config([f"algo={algo}", f"env={env}", f"budget={budget}"])
                held = {
                    f"{group}.{key}"
                    for group in cfg
                    if isinstance(cfg[group], DictConfig)
                    for key in cfg[group]
                }
                assert not held & gone, (algo, env, budget)
    released = compose_config(["algo=madpo_released", "env=Walker2d-6x1"])  # its preset, on every scenario
    assert (list(released.train.hidden), released.train.clip) == ([256, 256], 0.2)
    walker = compose_config(["env=Walker2d-6x1", "budget=paper"])  # the scenario's and the budget's
    assert (list(walker.train.hidden), walker.train.clip, walker.eval.interval) == ([256, 256], 0.05, 25)


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        (
            "env.n_envs=4",
            "unknown config key 'env.n_envs': its value's one key is train.n_envs; set train.n_envs=4",
        ),
        ("env.hidden=[8]", "set train.hidden=[8]"),
        ("env.actor_lr=1e-3", "set train.actor_lr=1e-3"),
        ("env.clip=0.1", "set train.clip=0.1"),
        ("budget.eval_interval=5", "its value's one key is eval.interval; set eval.interval=5"),
        ("budget.eval_episodes=5", "set eval.episodes=5"),
        ("budget.checkpoint_every=5", "set log.checkpoint_every=5"),
        ("train.activation=tanh", "unknown config key 'train.activation': removed (the networks are ReLU"),
        ("env.suite=dexhands", "unknown config key 'env.suite': removed"),
    ],
)
def test_an_override_of_a_second_name_says_which_key_to_set(override: str, expected: str) -> None:
    with pytest.raises(ConfigError) as raised:
        compose_config(["algo=madpo", override])
    assert expected in str(raised.value) and "\n" not in str(raised.value)


# A scenario and a budget file as the tree had them before each value had one key (a plugin's may still).
OLDER_SCENARIO_FILE = """\
name: HalfCheetah-6x1
suite: mamujoco
obs_mode: global
agent_obsk: 1
max_episode_steps: 1000
n_envs: 20
rollout_steps: 200
paper_steps: 10000000
hidden: [64, 64]
actor_lr: 0.0005
critic_lr: 0.0005
clip: 0.2
"""
OLDER_BUDGET_FILE = """\
name: smoke
total_steps: 20000
checkpoint_every: 1
eval_interval: 2
eval_episodes: 2
"""


def test_group_files_of_the_older_layout_give_their_values_to_the_one_keys(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    overrides = [
        ["algo=madpo"],
        ["algo=madpo_released"],
        ["algo=happo", "train.n_envs=4", "train.hidden=[8]", "eval.interval=3", "log.checkpoint_every=2"],
    ]
    today = [to_yaml(compose_config(o)) for o in overrides]
    tree = tmp_path / "conf"
    shutil.copytree(CONF_DIR, tree)
    (tree / "env" / "HalfCheetah-6x1.yaml").write_text(OLDER_SCENARIO_FILE)
    (tree / "budget" / "smoke.yaml").write_text(OLDER_BUDGET_FILE)
    monkeypatch.setattr(madpo.config, "CONF_DIR", tree)
    assert [to_yaml(compose_config(o)) for o in overrides] == today
    with pytest.raises(ConfigError, match="set train.n_envs=4"):  # where the older file still has the key
        compose_config(["env.n_envs=4"])


def write_older_layout(root: Path, cell: sweeps.Cell, older=older) -> Path:  # noqa: ANN001
    """Turn a prepared cell into what the older tree left on disk: its older config under its older id."""
    cell_dir = root / cell.cell_id
    text = older(cell.config_yaml)
    older_id = runstate.cell_id(cell.algo, cell.env, cell.seed, text)
    assert older_id != cell.cell_id
    (cell_dir / runstate.CONFIG_FILE).write_text(text)
    runstate.update_state(cell_dir, cell_id=older_id)
    cell_dir.rename(root / older_id)
    return root / older_id


def test_a_resumed_sweep_adopts_the_cells_written_under_the_older_layout(tmp_path: Path) -> None:
    spec = sweeps.load_sweep(_write(tmp_path, SWEEP))
    cells = sweeps.expand(spec)
    results = tmp_path / "results"
    root = results / "layout"
    sweeps.prepare(spec, cells, results)
    done, pending = cells
    runstate.update_state(root / done.cell_id, status="done")
    (root / done.cell_id / runstate.LOG_FILE).write_bytes(b"the finished run's log")
    older_dirs = [write_older_layout(root, cell) for cell in cells]
    # A crash between the rename and the config rewrite leaves today's id with the older config.
    older_dirs[1].rename(root / pending.cell_id)

    plans = sweeps.prepare(spec, cells, results)

    assert sorted(p.name for p in runstate.cell_dirs(root)) == sorted(c.cell_id for c in cells)
    for cell in cells:
        assert (root / cell.cell_id / runstate.CONFIG_FILE).read_text() == cell.config_yaml
        assert runstate.read_state(root / cell.cell_id)["cell_id"] == cell.cell_id
    assert [(p.status, p.action) for p in plans] == [("done", "skip"), ("pending", "run")]
    assert (root / done.cell_id / runstate.LOG_FILE).read_bytes() == b"the finished run's log"
    assert runstate.read_grid(root) == [c.cell_id for c in cells]


def test_a_resumed_sweep_adopts_the_cells_written_before_each_value_had_one_key(tmp_path: Path) -> None:
    spec = sweeps.load_sweep(_write(tmp_path, SWEEP))
    cells = sweeps.expand(spec)
    results = tmp_path / "results"
    root = results / "layout"
    sweeps.prepare(spec, cells, results)
    done, pending = cells
    runstate.update_state(root / done.cell_id, status="done")
    older_dirs = [write_older_layout(root, cell, with_second_names) for cell in cells]
    assert all("eval_interval" in (d / runstate.CONFIG_FILE).read_text() for d in older_dirs)

    plans = sweeps.prepare(spec, cells, results)

    assert sorted(p.name for p in runstate.cell_dirs(root)) == sorted(c.cell_id for c in cells)
    for cell in cells:
        assert (root / cell.cell_id / runstate.CONFIG_FILE).read_text() == cell.config_yaml
    assert [(p.status, p.action) for p in plans] == [("done", "skip"), ("pending", "run")]


def test_a_cell_a_process_runs_under_its_older_id_is_left_to_it(tmp_path: Path) -> None:
    spec = sweeps.load_sweep(_write(tmp_path, SWEEP))
    cells = sweeps.expand(spec)
    results = tmp_path / "results"
    sweeps.prepare(spec, cells, results)
    older_dir = write_older_layout(results / "layout", cells[0])
    worker = runstate.CellLock(older_dir)  # held, as by a worker of the older code
    assert worker.acquire()
    try:
        plans = sweeps.prepare(spec, cells, results)
    finally:
        worker.release()
    assert (plans[0].cell_dir, plans[0].status, plans[0].action) == (older_dir, "running", "skip")
    assert not (results / "layout" / cells[0].cell_id).exists()  # not started a second time
    assert (older_dir / runstate.CONFIG_FILE).read_text() == older(cells[0].config_yaml)
    sweeps.prepare(spec, cells, results)  # once the process is gone, the next start adopts it
    assert not older_dir.exists() and (results / "layout" / cells[0].cell_id).is_dir()


def test_the_dry_run_counts_older_cells_under_their_status(tmp_path: Path) -> None:
    path = _write(tmp_path, SWEEP)
    spec = sweeps.load_sweep(path)
    cells = sweeps.expand(spec)
    results = tmp_path / "results"
    sweeps.prepare(spec, cells, results)
    runstate.update_state(results / "layout" / cells[0].cell_id, status="done")
    older_dirs = [write_older_layout(results / "layout", cell) for cell in cells]
    result = CliRunner().invoke(app, ["sweep", str(path), "--dry-run", "--results-dir", str(results)])
    assert result.exit_code == 0, result.output
    assert "2 cells (1 done, 1 pending); a run would start or resume 1" in result.output
    assert all(d.is_dir() for d in older_dirs)  # a dry run renames nothing


def test_a_checkpoint_written_under_the_older_layout_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)
    today = compose_config(["algo=madpo", *TINY])
    train_run(OmegaConf.create(older(to_yaml(today), lam=0.1)), tmp_path, MemorySink())  # the older run
    assert train_run(today, tmp_path, MemorySink())["resumed_from"] == 6  # finished: not trained again
    with pytest.raises(TrainingError, match="different config"):
        train_run(compose_config(["algo=madpo", "algo.lam=0.3", *TINY]), tmp_path, MemorySink())


def test_a_checkpoint_written_before_each_value_had_one_key_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)
    today = compose_config(["algo=happo", *TINY])
    train_run(OmegaConf.create(with_second_names(to_yaml(today))), tmp_path, MemorySink())  # the older run
    assert train_run(today, tmp_path, MemorySink())["resumed_from"] == 6  # finished: not trained again
    with pytest.raises(TrainingError, match="different config"):
        train_run(compose_config(["algo=happo", "train.clip=0.1", *TINY]), tmp_path, MemorySink())


def _write(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "layout.yaml"
    path.write_text(body)
    return path


@pytest.mark.parametrize("identity", ["key: [unclosed", "- a list", 7])
def test_a_checkpoint_whose_identity_is_not_a_config_is_refused_in_one_line(
    identity: object, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)
    today = compose_config(["algo=madpo", *TINY])
    train_run(today, tmp_path, MemorySink())
    payload = checkpoint.load(tmp_path / CHECKPOINT_FILE)
    checkpoint.save(tmp_path / CHECKPOINT_FILE, {**payload, "identity": identity})
    before = (tmp_path / CHECKPOINT_FILE).read_bytes()
    with pytest.raises(TrainingError, match="different config") as raised:
        train_run(today, tmp_path, MemorySink())
    assert "\n" not in str(raised.value)
    assert (tmp_path / CHECKPOINT_FILE).read_bytes() == before


def test_only_scenarios_with_neighbourhoods_carry_agent_obsk_and_older_configs_drop_it() -> None:
    assert compose_config(["env=Walker2d-6x1", "env.agent_obsk=2"]).env.agent_obsk == 2
    for env in ("MuJoCo-ShadowHandPen", "MuJoCo-ShadowHandOver"):
        today = compose_config([f"env={env}"])
        assert "agent_obsk" not in today.env
        data = OmegaConf.to_container(today, resolve=False)
        data["env"]["agent_obsk"] = 1  # as the tree wrote it before: accepted and unread
        assert to_yaml(upgrade_config(OmegaConf.create(data))) == to_yaml(today)
    with pytest.raises(ConfigError, match="env.agent_obsk"):
        compose_config(["env=MuJoCo-ShadowHandPen", "env.agent_obsk=2"])
