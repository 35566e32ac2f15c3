"""benchmarks/measure_reference_scores.py: which scenarios it measures into which file, and bad input
(names, options, files) stopping in one line before anything is measured, with the file untouched.

The scenario names are checked by the catalog, which also refuses names that cannot be part of a run
directory or a cell id.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from madpo.envs import catalog

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "measure_reference_scores.py"
TASK = REPO / "examples" / "pettingzoo_task" / "multiwalker.py"


def measure(*args: str, plugins: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "MADPO_PLUGINS"}
    if plugins is not None:
        env["MADPO_PLUGINS"] = str(plugins)
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=120
    )


def one_line(done: subprocess.CompletedProcess[str]) -> str:
    assert done.returncode != 0 and not done.stdout
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    return lines[0]


def test_a_new_file_gets_the_scenarios_named(tmp_path: Path) -> None:
    scores = tmp_path / "scores.json"
    done = measure("--episodes", "2", "--file", str(scores), "Walker2d-2x3")
    assert done.returncode == 0, done.stderr
    data = json.loads(scores.read_text())
    assert list(data["scenarios"]) == ["Walker2d-2x3"] and data["random_measured"]["scenarios"] == [
        "Walker2d-2x3"
    ]
    entry = data["scenarios"]["Walker2d-2x3"]
    assert entry["random_episodes"] == 2 and entry["random_seed"] == 0 and entry["random_return_std"] >= 0
    assert oct(scores.stat().st_mode & 0o777) == "0o644"
    assert [p.name for p in tmp_path.iterdir()] == ["scores.json"]  # no temporary file left


@pytest.mark.parametrize(
    "args, expected",
    [
        (["Nope-1x1"], "unknown scenario 'Nope-1x1'"),
        (["Walker2d-2x3", "pettingzoo"], "what it builds is set per run"),
        (["ShadowHandOver"], "needs Isaac Gym"),
        ([], "no plugin scenario to measure into"),
    ],
)
def test_a_name_that_cannot_be_measured_stops_before_any_is(
    tmp_path: Path, args: list[str], expected: str
) -> None:
    scores = tmp_path / "scores.json"
    scores.write_text('{"version": 1, "scenarios": {"Kept-1x1": {"random_return": 1.0}}}')
    before = scores.read_text()
    line = one_line(measure("--episodes", "2", "--file", str(scores), *args))
    assert line.startswith("measure_reference_scores: ") and expected in line
    assert scores.read_text() == before


@pytest.mark.parametrize(
    "args, expected",
    [
        (["--episodes", "1"], "--episodes must be at least 2, got 1"),
        (["--seed", "-1"], "--seed must be at least 0, got -1"),
    ],
)
def test_bad_options_are_one_line(args: list[str], expected: str) -> None:
    done = measure(*args, "Walker2d-2x3")
    assert done.returncode == 2 and expected in done.stderr.strip().splitlines()[-1]


@pytest.mark.parametrize(
    "content, expected",
    [
        ("{not json", "unreadable"),
        ('{"entries": {}}', "expected an object with a 'scenarios' mapping"),
        ('{"scenarios": {"Walker2d-2x3": null}}', "the entries of Walker2d-2x3 are not objects"),
    ],
)
def test_a_damaged_file_is_one_line_and_kept(tmp_path: Path, content: str, expected: str) -> None:
    scores = tmp_path / "scores.json"
    scores.write_text(content)
    line = one_line(measure("--episodes", "2", "--file", str(scores), "Walker2d-2x3"))
    assert expected in line and line.endswith("nothing measured")
    assert scores.read_text() == content


def test_a_file_in_a_missing_directory_stops_before_measuring(tmp_path: Path) -> None:
    line = one_line(measure("--file", str(tmp_path / "no" / "scores.json"), "Walker2d-2x3"))
    assert "does not exist or is not writable; nothing measured" in line


def test_with_a_file_of_its_own_the_default_is_the_plugins_scenarios(tmp_path: Path) -> None:
    pytest.importorskip("Box2D", reason="PettingZoo's SISL envs need pettingzoo[sisl]")
    scores = tmp_path / "scores.json"
    done = measure("--episodes", "2", "--file", str(scores), plugins=TASK)
    assert done.returncode == 0, done.stderr
    assert list(json.loads(scores.read_text())["scenarios"]) == ["Multiwalker-2x4"]


@pytest.mark.parametrize("name", ["", "my_task", "a/b", "-x", "two words", "true", "Null", "1e3", "1.5"])
def test_a_scenario_name_that_cannot_name_a_run_is_refused(name: str) -> None:
    with pytest.raises(ValueError, match="scenario names are letters, digits"):
        catalog.pettingzoo_task(name)
    assert name not in catalog.all_scenarios()


def test_every_built_in_scenario_name_is_valid() -> None:
    names = catalog.built_in_scenarios()
    assert "HalfCheetah-6x1" in names and "pettingzoo" in names
    assert all(catalog.SCENARIO_NAME_RE.fullmatch(name) for name in catalog.all_scenarios())
