"""scripts/validation_docs.sh hands --reps to the equal-seeds script in both spellings."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "validation_docs.sh"


def stub(path: Path, log: Path) -> None:
    path.write_text(f'#!/usr/bin/env bash\necho "$(basename "$0") $*" >> {log}\n')
    path.chmod(0o755)


@pytest.mark.parametrize(
    ("given", "reps"), [([], "2000"), (["--reps", "500"], "500"), (["--reps=700"], "700")]
)
def test_reps_reaches_the_equal_seeds_script(tmp_path: Path, given: list[str], reps: str) -> None:
    # a copy of the script in a repository of its own, so that nothing is copied into the real docs/
    repo = tmp_path / "repo"
    (repo / "scripts").mkdir(parents=True)
    (repo / "docs" / "validation").mkdir(parents=True)
    (repo / "docs" / "validation" / "harl_reference.csv").write_text("scenario,seed,env_steps\n")
    script = repo / "scripts" / SCRIPT.name
    shutil.copy(SCRIPT, script)
    log = tmp_path / "calls.log"
    stub(tmp_path / "madpo", log)  # stands in for the report, which the docs tests check on their own
    stub(tmp_path / "python", log)
    env = {**os.environ, "MADPO": str(tmp_path / "madpo")}
    done = subprocess.run(["bash", str(script), *given], env=env, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    calls = log.read_text().splitlines()
    assert calls[0].startswith("madpo report validation --name validation --reference HARL HAPPO=")
    assert calls[0].split()[len(calls[0].split()) - len(given) :] == given  # the report gets them too
    assert calls[1].startswith("madpo report validation --name validation_train --metric train")
    assert calls[1].split()[len(calls[1].split()) - len(given) :] == given
    assert (
        calls[-1]
        == f"python scripts/validation_equal_seeds.py --reps {reps} --csv docs/validation/equal_seeds.csv"
    )
