"""A config written under an older layout of the Hydra tree is the same run: it upgrades to today's config
(madpo.config.upgrade_resolved), a resumed sweep adopts its cells under today's ids, a checkpoint still
matches its run. The layout change pinned here: MADPO's lambda and sigma moved from env/<scenario>.yaml
(as env.lam, env.sigma) to paper_table/madpo/<scenario>.yaml."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from fake_vec_env import make_fake_vec_env
from omegaconf import OmegaConf
from typer.testing import CliRunner

import madpo.envs
from harness import runstate
from harness import sweep as sweeps
from harness.cli import app
from madpo import checkpoint
from madpo.config import CONF_DIR, algorithms, compose_config, to_yaml, upgrade_config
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


def write_older_layout(root: Path, cell: sweeps.Cell) -> Path:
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
