"""`madpo train`: bad input fails in one line before any work; a good run leaves config.yaml and run.mcap."""

from __future__ import annotations

from pathlib import Path

import pytest
from fake_vec_env import make_fake_vec_env
from typer.testing import CliRunner

import madpo.envs
from harness.cli import app
from harness.runlog import read_run
from madpo import metrics as M
from madpo.sink import TOPIC_ITERATION

TINY = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=300"]


@pytest.fixture
def fake_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)


def invoke(*args: str):
    return CliRunner().invoke(app, ["train", *args])


def test_train_writes_config_and_a_complete_log(tmp_path: Path, fake_env: None) -> None:
    result = invoke("algo=happo", *TINY, "--run-dir", str(tmp_path / "run"))
    assert result.exit_code == 0, result.output
    assert "done: 300 env steps" in result.output
    assert "name: happo" in (tmp_path / "run" / "config.yaml").read_text()
    log = read_run(tmp_path / "run" / "run.mcap")
    assert log.complete and log.problem is None
    assert [r[M.ITERATION] for r in log.records[TOPIC_ITERATION]] == [0, 1, 2]
    assert "yaml" in log.metadata["config"]


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("algo=nope", "unknown algorithm 'nope'"),
        ("env=Hopper-1x3", "unknown scenario 'Hopper-1x3'"),
        ("algo.lam=1.5", "algo.lam=1.5: must be a finite number in [0, 1]"),
        ("algo.sigma=0", "algo.sigma=0: must be a finite number > 0"),
        ("train.n_env=3", "unknown config key 'train.n_env'"),
    ],
)
def test_bad_input_is_one_line_and_starts_nothing(
    override: str, message: str, tmp_path: Path, fake_env: None
) -> None:
    extra = [] if override.startswith("algo=") else ["algo=madpo"]
    result = invoke(*extra, override, "--run-dir", str(tmp_path / "run"))
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("madpo: error: ") and message in lines[0], result.output
    assert not (tmp_path / "run").exists()


def test_a_run_dir_holding_another_config_is_left_alone(tmp_path: Path, fake_env: None) -> None:
    assert invoke("algo=happo", *TINY, "--run-dir", str(tmp_path)).exit_code == 0

    def files() -> dict[str, bytes]:  # every file under the run dir, the kept policies/ included
        return {str(p.relative_to(tmp_path)): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}

    before = files()
    assert any(name.startswith("policies/") for name in before)
    result = invoke("algo=mappo", *TINY, "--run-dir", str(tmp_path))
    assert result.exit_code == 2 and "holds a run with a different config" in result.output
    assert files() == before


def test_a_nan_stops_the_command_with_the_iteration_named(tmp_path: Path, fake_env: None) -> None:
    result = invoke(
        "algo=mappo",
        "train.actor_lr=1e30",
        "train.critic_lr=1e30",
        *TINY[:-1],
        "budget.total_steps=4000",
        "--run-dir",
        str(tmp_path),
    )
    assert result.exit_code == 2
    assert result.output.startswith("madpo: error: iteration ") and " is " in result.output
    assert not read_run(tmp_path / "run.mcap").complete
