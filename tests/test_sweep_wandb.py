"""`madpo sweep --wandb`: one W&B run per cell, named by its cell id, grouped by the sweep, with the cell's
resolved config; the switch reaches every executor (in-process, local workers, the pickled Slurm task).
Read back from W&B's offline files (WANDB_MODE=offline, WANDB_DIR in a temporary directory)."""

from __future__ import annotations

import json
import pickle
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_loggers import read_wandb_offline_run
from typer.testing import CliRunner

import madpo.envs
from harness import runstate
from harness.cli import app
from tests.fake_vec_env import make_fake_vec_env

SWEEP = """\
name: wb-sweep
budget: smoke
algorithms: [happo]
scenarios: [HalfCheetah-6x1]
seeds: 2
overrides: {train.n_envs: 2, train.rollout_steps: 50, budget.total_steps: 200, eval.episodes: 1}
"""


@pytest.fixture
def offline_wandb(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    wandb = pytest.importorskip("wandb")
    root = tmp_path / "wb"
    root.mkdir()
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(root))
    monkeypatch.setenv("WANDB_SILENT", "true")
    wandb.teardown()  # W&B keeps the settings of a process's first run; this test's WANDB_DIR is a new one
    yield root / "wandb"
    wandb.teardown()


def _runs(wandb_dir: Path) -> dict[str, tuple[object, list[dict[str, str]], list[int]]]:
    runs = [read_wandb_offline_run(offline) for offline in sorted(wandb_dir.glob("offline-run-*"))]
    by_name = {run.display_name: (run, history, exits) for run, history, exits in runs}
    assert len(by_name) == len(runs)  # one run per cell, no two of the same name
    return by_name


def test_a_two_cell_sweep_writes_one_wandb_run_per_cell(
    tmp_path: Path, offline_wandb: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)
    path = tmp_path / "wb-sweep.yaml"
    path.write_text(SWEEP)
    results = tmp_path / "results"
    args = ["sweep", str(path), "--executor", "inprocess", "--wandb", "--results-dir", str(results)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    cells = runstate.cell_dirs(results / "wb-sweep")
    assert len(cells) == 2
    runs = _runs(offline_wandb)
    assert sorted(runs) == sorted(cell.name for cell in cells)
    for cell in cells:
        run, history, exits = runs[cell.name]
        assert (run.run_group, run.project) == ("wb-sweep", "madpo")
        config = {item.key: item.value_json for item in run.config.update}
        assert '"happo"' in config["algo"] and '"HalfCheetah-6x1"' in config["env"]
        assert json.loads(config["budget"])["total_steps"] == 200  # the resolved config, overrides applied
        assert any("eval/return" in row for row in history) and exits == [0]


def test_without_the_switch_a_sweep_writes_no_wandb_run(
    tmp_path: Path, offline_wandb: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from test_runner import setup_sweep
    from test_runner_fakes import fake_train

    from harness import sweep as sweeps
    from harness.executors import make_executor

    _, plans = setup_sweep(tmp_path)
    executor = make_executor("inprocess", train_fn=fake_train)
    assert set(sweeps.run_cells(plans[:1], executor).values()) == {"done"}
    assert not offline_wandb.exists()


def test_the_sweep_switch_reaches_the_cells_a_local_worker_runs(tmp_path: Path, offline_wandb: Path) -> None:
    """The local executor hands --wandb to its worker processes on their command line."""
    from test_runner import setup_sweep
    from test_runner_fakes import fake_train

    from harness import sweep as sweeps
    from harness.executors import ExecutorSettings, make_executor

    _, plans = setup_sweep(tmp_path)
    executor = make_executor("local", ExecutorSettings(workers=1), fake_train, wandb=True)
    assert set(sweeps.run_cells(plans[:1], executor).values()) == {"done"}
    (cell_id,) = _runs(offline_wandb)  # the fake trainer logs no scalars: the run itself is the check
    run, _, exits = _runs(offline_wandb)[cell_id]
    assert (cell_id, run.run_group, exits) == (plans[0].cell_dir.name, "fake", [0])


def test_the_slurm_task_keeps_the_switch_when_pickled_for_a_requeue() -> None:
    pytest.importorskip("submitit")
    from harness.executors.slurm import CellTask

    assert pickle.loads(pickle.dumps(CellTask(wandb=True))).wandb is True
    older = CellTask()
    del older.wandb  # a task pickled before the switch existed
    assert getattr(pickle.loads(pickle.dumps(older)), "wandb", False) is False
