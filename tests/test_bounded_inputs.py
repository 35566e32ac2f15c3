"""Bounded inputs: sweep files that are too big, not files, or alias bombs; names matched whole; values in
error messages cut short; sbatch options that are strings; sizes that allocate, capped unless allowed."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness import sweep as sweeps
from harness.cli import app
from harness.sweep import language
from madpo.config import ConfigError, compose_config

GOOD = "name: x\nbudget: smoke\nalgorithms: [happo]\nscenarios: [HalfCheetah-6x1]\nseeds: 1\n"


def sweep_cli(tmp_path: Path, path: Path) -> tuple[int, str]:
    results = tmp_path / "results"
    result = CliRunner().invoke(app, ["sweep", str(path), "--dry-run", "--results-dir", str(results)])
    return result.exit_code, result.output.strip()


def one_line_error(tmp_path: Path, text: str) -> str:
    path = tmp_path / "x.yaml"
    path.write_text(text)
    started = time.monotonic()
    code, message = sweep_cli(tmp_path, path)
    assert time.monotonic() - started < 20
    assert code == 2, message
    assert len(message.splitlines()) == 1, message[:500]
    assert len(message) < 600, message[:600]
    return message


def test_an_alias_bomb_in_overrides_is_one_short_line(tmp_path: Path) -> None:
    # a million values under train.hidden: once a 3.3 MB error line
    message = one_line_error(tmp_path, GOOD + "overrides:\n  train.hidden: " + _inline(6))
    assert "aliases (*name) expanded the file holds more than 100,000 values" in message


def _inline(levels: int) -> str:
    """A flow sequence nesting `levels` anchored lists of ten aliases (10**levels values)."""
    text = "&l0 [" + ", ".join(["1"] * 10) + "]"
    for i in range(1, levels):
        text = f"&l{i} [{text}, " + ", ".join([f"*l{i - 1}"] * 9) + "]"
    return text + "\n"


def test_an_alias_bomb_in_slurm_additional_is_one_line_in_little_time(tmp_path: Path) -> None:
    # a billion values as an sbatch option: once over 60 s and 1.37 GB turning it into a string
    text = GOOD + "executor:\n  slurm:\n    additional: {constraint: " + _inline(9).strip() + "}\n"
    message = one_line_error(tmp_path, text)
    assert "aliases" in message


def test_a_self_containing_alias_is_refused(tmp_path: Path) -> None:
    message = one_line_error(tmp_path, GOOD + "overrides: {train.hidden: &h [1, *h]}\n")
    assert "aliases" in message


def test_a_few_aliases_are_fine(tmp_path: Path) -> None:
    path = tmp_path / "x.yaml"
    path.write_text(
        "name: x\nbudget: smoke\nalgorithms: [happo, mappo]\nscenarios: [HalfCheetah-6x1]\nseeds: 1\n"
        "per_algorithm:\n  happo: &small {train.n_envs: 2}\n  mappo: *small\n"
    )
    cells = sweeps.expand(sweeps.load_sweep(path))
    assert {c.config.train.n_envs for c in cells} == {2}


def test_an_sbatch_option_must_be_a_string(tmp_path: Path) -> None:
    message = one_line_error(tmp_path, GOOD + "executor: {slurm: {additional: {constraint: [a, b]}}}\n")
    assert "executor.slurm.additional.constraint: an sbatch option's value must be a string" in message
    message = one_line_error(tmp_path, GOOD + "executor: {slurm: {additional: {nodes: 1}}}\n")
    assert "must be a string (quote it)" in message
    path = tmp_path / "ok.yaml"
    path.write_text(GOOD + "executor: {slurm: {additional: {qos: normal, nodes: '1'}}}\n")
    assert sweeps.load_sweep(path).executor.slurm.additional == {"qos": "normal", "nodes": "1"}


def test_a_long_value_in_an_error_is_cut(tmp_path: Path) -> None:
    # a long literal (no aliases) of the wrong type: the message quotes its start and says how long it was
    long_value = "[" + ", ".join(["'abcdefgh'"] * 5000) + "]"
    message = one_line_error(tmp_path, GOOD + f"overrides: {{train.n_envs: {long_value}}}\n")
    assert "overrides.train.n_envs: must be an integer" in message and "characters)" in message


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom"])
def test_a_device_is_not_read(tmp_path: Path, device: str) -> None:
    if not os.path.exists(device):
        pytest.skip(f"no {device}")
    started = time.monotonic()
    code, message = sweep_cli(tmp_path, Path(device))
    assert time.monotonic() - started < 10
    assert code == 2 and message == f"madpo: error: {device}: not a regular file; a sweep file is a YAML file"


def test_a_fifo_is_refused_without_waiting(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    code, message = sweep_cli(tmp_path, fifo)
    assert code == 2 and "not a regular file" in message


def test_a_file_above_the_size_limit_is_refused_before_parsing(tmp_path: Path) -> None:
    path = tmp_path / "big.yaml"
    path.write_text(GOOD + "# " + "x" * language.MAX_FILE_BYTES + "\n")
    code, message = sweep_cli(tmp_path, path)
    assert code == 2 and len(message.splitlines()) == 1
    assert f"more than a sweep file's limit of {language.MAX_FILE_BYTES:,}" in message


@pytest.mark.parametrize("name", ["nl\n", "x\n", "a/b", ".hidden", "x\r"])
def test_sweep_names_are_matched_whole(tmp_path: Path, name: str) -> None:
    path = tmp_path / "x.yaml"
    path.write_text(GOOD.replace("name: x\n", f"name: {name!r}\n".replace("'", '"')))
    with pytest.raises(sweeps.SweepError, match="name: must be a name"):
        sweeps.load_sweep(path)
    assert sweeps.NAME_RE.match(name) is None
    assert not (tmp_path / "results").exists()


# ---- sizes that allocate

BASE = ["algo=madpo", "env=HalfCheetah-6x1", "budget=smoke"]
LARGE = [
    ("train.hidden=[200000,200000]", "train.hidden=[200000, 200000]: more than 8,192"),
    ("train.n_envs=1000000", "train.n_envs=1000000: more than 4,096"),
    ("train.rollout_steps=10000000", "train.rollout_steps=10000000: more than 100,000"),
    ("algo.divergence_samples=1000000", "algo.divergence_samples=1000000: more than 16,384"),
    ("eval.episodes=100000000", "eval.episodes=100000000: more than 10,000"),
    ("eval.n_envs=100000", "eval.n_envs=100000: more than 4,096"),
]


@pytest.mark.parametrize(("override", "expected"), LARGE, ids=[c[0] for c in LARGE])
def test_sizes_that_allocate_have_an_upper_bound_one_can_raise(
    monkeypatch: pytest.MonkeyPatch, override: str, expected: str
) -> None:
    monkeypatch.delenv("MADPO_ALLOW_LARGE", raising=False)
    with pytest.raises(ConfigError) as caught:
        compose_config([*BASE, override])
    message = str(caught.value)
    assert message.startswith(expected) and "set MADPO_ALLOW_LARGE=1" in message
    monkeypatch.setenv("MADPO_ALLOW_LARGE", "1")
    extra = ["train.rollout_steps=2"] if "n_envs" in override else ["train.n_envs=1"]
    cfg = compose_config([*BASE, override, *extra])
    key, _, value = override.partition("=")
    node = cfg
    for part in key.split("."):
        node = node[part]
    assert str(node).replace(" ", "") == value


def test_a_huge_rollout_is_refused_even_when_each_size_is_fine(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MADPO_ALLOW_LARGE", raising=False)
    with pytest.raises(ConfigError, match="transitions per iteration, more than 1,000,000"):
        compose_config([*BASE, "train.n_envs=4000", "train.rollout_steps=1000"])


def test_the_size_limits_leave_the_resolved_config_and_the_run_id_alone(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from harness import runstate
    from madpo.config import to_yaml

    monkeypatch.delenv("MADPO_ALLOW_LARGE", raising=False)
    plain = to_yaml(compose_config(BASE))
    monkeypatch.setenv("MADPO_ALLOW_LARGE", "1")
    allowed = to_yaml(compose_config(BASE))
    assert plain == allowed and "ALLOW" not in plain.upper()
    assert runstate.cell_id("madpo", "HalfCheetah-6x1", 0, plain) == runstate.cell_id(
        "madpo", "HalfCheetah-6x1", 0, allowed
    )


def test_madpo_train_refuses_a_huge_network_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("MADPO_ALLOW_LARGE", raising=False)
    result = CliRunner().invoke(
        app, ["train", *BASE, "train.hidden=[200000,200000]", "--run-dir", str(tmp_path / "run")]
    )
    assert result.exit_code == 2, result.output
    message = result.output.strip()
    assert len(message.splitlines()) == 1 and "MADPO_ALLOW_LARGE=1" in message, message


def test_slurm_settings_built_in_code_take_string_options_only() -> None:
    from harness.executors import ExecutorError, ExecutorSettings, SlurmSettings
    from harness.executors.slurm import SlurmExecutor

    with pytest.raises(ExecutorError, match="additional.constraint: an sbatch option and its value must be"):
        SlurmExecutor(ExecutorSettings(slurm=SlurmSettings(additional={"constraint": ["a", "b"]})))
