"""A run records the MADPO_PLUGINS it was trained with (plugins.json), for `madpo eval` to load later."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from harness import runstate
from madpo.plugins import ENV_VAR


def test_file_entries_are_made_absolute_and_modules_kept(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(ENV_VAR, os.pathsep.join(["plugins/reach.py", "mypackage.myalgo", " "]))
    runstate.record_plugins(tmp_path)
    data = json.loads((tmp_path / runstate.PLUGINS_FILE).read_text())
    assert data == {
        ENV_VAR: [str(tmp_path / "plugins" / "reach.py"), "mypackage.myalgo"],
        "cwd": str(tmp_path),
    }
    assert runstate.recorded_plugins(tmp_path) == data[ENV_VAR]


def test_without_plugins_nothing_is_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    runstate.record_plugins(tmp_path)
    assert not (tmp_path / runstate.PLUGINS_FILE).exists() and runstate.recorded_plugins(tmp_path) == []


@pytest.mark.parametrize("text", ["{not json", '{"MADPO_PLUGINS": [""]}', "[1]"])
def test_a_damaged_record_is_one_line(tmp_path: Path, text: str) -> None:
    (tmp_path / runstate.PLUGINS_FILE).write_text(text)
    with pytest.raises(runstate.RunStateError) as refused:
        runstate.recorded_plugins(tmp_path)
    message = str(refused.value)
    assert "\n" not in message and message.startswith(f"{tmp_path / runstate.PLUGINS_FILE}: ")


def test_a_sweep_cell_records_them(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from test_runner import setup_sweep
    from test_runner_fakes import fake_train

    from harness import sweep as sweeps
    from harness.executors import make_executor

    _, plans = setup_sweep(tmp_path)  # composed before the variable is set: the module does not exist
    monkeypatch.setenv(ENV_VAR, "mypackage.myalgo")  # recorded as given; the fake trainer imports nothing
    assert set(sweeps.run_cells(plans[:1], make_executor("inprocess", train_fn=fake_train)).values()) == {
        "done"
    }
    assert runstate.recorded_plugins(plans[0].cell_dir) == ["mypackage.myalgo"]
    assert runstate.recorded_plugins(plans[1].cell_dir) == []  # not run
