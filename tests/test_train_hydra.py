"""Hydra's habits on `madpo train`: -m sweeps, a comma list without -m, --cfg, the default run directory
named after the overrides, shell completion of names and keys, and plain progress lines off a terminal."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from fake_vec_env import make_fake_vec_env
from typer.testing import CliRunner

import harness.commands.sweep
import madpo.envs
from harness import completion, multirun
from harness import sweep as sweeps
from harness.cli import app
from harness.commands import train as train_command

TINY = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=200"]


@pytest.fixture
def fake_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)


@pytest.fixture
def in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    return tmp_path


def invoke(*args: str):
    return CliRunner().invoke(app, ["train", *args])


def test_dash_m_runs_the_cross_product_as_a_resumable_sweep(
    in_tmp: Path, fake_env: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    original = harness.commands.sweep.sweep_command

    def in_process(**kwargs):  # the local executor's workers would not see the fake env
        return original(**kwargs, executor="inprocess")

    monkeypatch.setattr(harness.commands.sweep, "sweep_command", in_process)
    args = ["-m", "algo=happo,mappo", "seed=1,2", "train.actor_lr=0.0005,0.001", *TINY]
    result = invoke(*args)
    assert result.exit_code == 0, result.output
    name = multirun.sweep_name(args[1:])
    assert name.startswith("train-") and sweeps.NAME_RE.match(name)
    assert f"sweep {name}: 8 cells, 8 to run (0 resuming)" in result.output
    assert "8 of 8 cells done, 0 failed" in result.output
    spec = sweeps.load_sweep(in_tmp / "results" / name / "sweep.yaml")
    cells = sweeps.expand(spec)
    combos = {(c.algo, c.seed, c.overrides["train.actor_lr"]) for c in cells}
    assert combos == {(a, s, lam) for a in ("happo", "mappo") for s in (1, 2) for lam in (0.0005, 0.001)}
    assert all(c.config.train.hidden == [16, 16] and c.total_steps == 200 for c in cells)
    # the same command again finds the same cells, all done
    again = invoke(*args)
    assert again.exit_code == 0, again.output
    assert f"sweep {name}: 8 cells, 0 to run" in again.output
    # the overrides in another order are the same sweep
    assert multirun.sweep_name(list(reversed(args[1:]))) == name


def test_dash_m_input_errors_are_one_line(in_tmp: Path) -> None:
    for args, message in [
        (["-m", "budget=smoke,short"], "a -m sweep runs one budget"),
        (["-m", "seed=1,x"], "seed must be integers"),
        (["-m", "algo=happo,nope"], "unknown algorithm 'nope'"),
        (["-m", "algo=happo,mappo", "--run-dir", "x"], "leave --run-dir out"),
    ]:
        result = invoke(*args)
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert result.exit_code == 2 and len(lines) == 1 and message in lines[0], result.output


def test_values_split_on_top_level_commas_only() -> None:
    assert multirun.split_values("happo,mappo") == ["happo", "mappo"]
    assert multirun.split_values("[16,16]") == ["[16,16]"]
    assert multirun.split_values("[16,16],[32,32]") == ["[16,16]", "[32,32]"]
    assert multirun.split_values("'a,b'") == ["'a,b'"]
    assert multirun.split_values("range(1,4)") == ["1", "2", "3"]
    _, text = multirun.sweep_text(
        ["seed=range(1,3)", "train.hidden=[8,8],[16,16]", "algo.lam=0.2"],
        {"algo": "happo", "env": "HalfCheetah-6x1", "seed": 1, "budget": "smoke"},
    )
    data = yaml.safe_load(text)
    assert data["seeds"] == [1, 2] and data["algorithms"] == ["happo"]
    assert data["axes"] == {"train.hidden": [[8, 8], [16, 16]]} and data["overrides"] == {"algo.lam": 0.2}


def test_a_comma_list_without_dash_m_says_to_use_it(in_tmp: Path) -> None:
    result = invoke("algo=happo,mappo", "seed=2")
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == 2 and len(lines) == 1, result.output
    assert "use -m (madpo train -m algo=happo,mappo seed=2) or madpo sweep" in lines[0]
    assert "unknown algorithm" not in result.output
    assert not (in_tmp / "results").exists()
    assert invoke("train.hidden=[16,16]", "--cfg").exit_code == 0  # a list value is not a comma list


def test_cfg_prints_the_resolved_config_and_trains_nothing(in_tmp: Path) -> None:
    from madpo.config import compose_config, to_yaml

    result = invoke("--cfg", "algo=madpo", "budget=smoke", "algo.lam=0.3")
    assert result.exit_code == 0, result.output
    assert result.stdout == to_yaml(compose_config(["algo=madpo", "budget=smoke", "algo.lam=0.3"]))
    assert invoke("--cfg", "job", "algo=mappo").stdout == to_yaml(compose_config(["algo=mappo"]))  # Hydra's
    assert not (in_tmp / "results").exists()
    bad = invoke("--cfg", "algo=madpo", "algo.lam=7")
    assert bad.exit_code == 2 and "algo.lam=7" in bad.output
    sweep = invoke("-m", "--cfg", "algo=happo,mappo")  # -m: the sweep file it would run
    assert sweep.exit_code == 0 and yaml.safe_load(sweep.stdout)["algorithms"] == ["happo", "mappo"]
    assert not (in_tmp / "results").exists()


def test_default_run_dirs_differ_by_override_so_variants_never_collide(in_tmp: Path, fake_env: None) -> None:
    plain = train_command.default_run_dir("happo", "HalfCheetah-6x1", 1)
    assert plain == Path("results/train/happo-HalfCheetah-6x1-s1")
    assert train_command.default_run_dir("happo", "HalfCheetah-6x1", 1, ["algo=happo", "seed=1"]) == plain
    first = invoke("algo=happo", *TINY)
    second = invoke("algo=happo", *TINY, "train.actor_lr=0.001")
    assert first.exit_code == 0 and second.exit_code == 0, first.output + second.output
    dirs = sorted(p.name for p in (in_tmp / "results" / "train").iterdir())
    assert len(dirs) == 2 and all(d.startswith("happo-HalfCheetah-6x1-s1-") for d in dirs), dirs
    reordered = train_command.default_run_dir("happo", "HalfCheetah-6x1", 1, [*reversed(TINY), "algo=happo"])
    assert reordered.name in dirs  # the same overrides in any order: the same run, resumed
    third = invoke(*reversed(TINY), "algo=happo")
    assert third.exit_code == 0 and "holds a run" not in third.output, third.output


def test_completion_offers_names_and_config_keys() -> None:
    assert "happo" in completion.complete_algorithm("ha") and "mappo" not in completion.complete_algorithm(
        "ha"
    )
    assert completion.complete_scenario("HalfCheetah-6") == ["HalfCheetah-6x1"]
    assert completion.complete_budget("sm") == ["smoke"]
    assert completion.complete_override([], "algo=ma") == [
        f"algo={name}" for name in ("madpo", "madpo_released", "mappo")
    ]
    assert completion.complete_override([], "algo=happo,ma")[0] == "algo=happo,madpo"
    assert completion.complete_override([], "env=Ant-4") == ["env=Ant-4x2"]
    assert completion.complete_override([], "budget=") == ["budget=paper", "budget=short", "budget=smoke"]
    keys = completion.complete_override([], "train.n_")
    assert "train.n_envs=" in keys and all(k.startswith("train.n_") for k in keys)
    assert "algo=" in completion.complete_override([], "al")
    assert "algo.name=" not in completion.complete_override([], "algo.")
    assert "algo.sigma=" in completion.complete_override(["algo=madpo"], "algo.s")  # the chosen algorithm's
    assert completion.complete_override([], "nothing.like.this") == []


def test_completion_of_sweep_files_and_names(in_tmp: Path) -> None:
    (in_tmp / "sweeps").mkdir()
    (in_tmp / "sweeps" / "smoke.yaml").write_text("name: smoke\n")
    (in_tmp / "results" / "demo").mkdir(parents=True)
    (in_tmp / "results" / "demo" / "sweep.yaml").write_text("name: demo\n")
    (in_tmp / "results" / "train").mkdir()  # run directories, not a sweep
    assert completion.complete_sweep_file("sm") == ["sweeps/smoke.yaml"]
    assert completion.complete_sweep_file("sweeps/") == ["sweeps/smoke.yaml"]
    assert completion.complete_sweep_name("") == ["demo"]


def test_the_shell_gets_the_completions_through_click(in_tmp: Path) -> None:
    result = CliRunner().invoke(
        app,
        [],
        prog_name="madpo",
        env={"_MADPO_COMPLETE": "complete_bash", "COMP_WORDS": "madpo train algo=hap", "COMP_CWORD": "2"},
    )
    assert "algo=happo" in result.output


def test_off_a_terminal_progress_is_plain_whole_lines(
    tmp_path: Path, fake_env: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(train_command, "PLAIN_PROGRESS_SECONDS", 0.0)  # a line per iteration
    result = invoke("algo=happo", *TINY[:-1], "budget.total_steps=300", "--run-dir", str(tmp_path / "run"))
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if "steps/s" in line]
    assert len(lines) == 3, result.output
    assert lines[-1].startswith("happo HalfCheetah-6x1 s1: 300/300 steps (100%), return ")
    assert all(ch.isascii() for ch in result.output), result.output  # no bar glyphs
    monkeypatch.setattr(train_command, "PLAIN_PROGRESS_SECONDS", 3600.0)
    quiet = invoke("algo=mappo", *TINY[:-1], "budget.total_steps=300", "--run-dir", str(tmp_path / "r2"))
    shown = [line for line in quiet.output.splitlines() if "steps/s" in line]
    assert [line.split(":")[1].split(",")[0] for line in shown] == [
        " 100/300 steps (33%)",
        " 300/300 steps (100%)",
    ]
