"""The Slurm executor's start-up errors are one line: sbatch on PATH but no controller."""

from __future__ import annotations

import os
from pathlib import Path

from madpo_process import run_madpo

NO_CONTROLLER = (
    "#!/bin/sh\n"
    'echo "$(basename "$0"): error: resolve_ctls_from_dns_srv: res_nsearch error: Unknown host" >&2\n'
    'echo "$(basename "$0"): fatal: Could not establish a configuration source" >&2\n'
    "exit 1\n"
)


def test_sbatch_without_a_reachable_controller_is_one_line_and_writes_nothing(tmp_path: Path) -> None:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for command in ("sbatch", "srun", "squeue", "sacct", "scontrol"):
        (bin_dir / command).write_text(NO_CONTROLLER)
        (bin_dir / command).chmod(0o755)
    sweep = tmp_path / "s.yaml"
    sweep.write_text("name: s\nbudget: smoke\nalgorithms: [happo]\nscenarios: [HalfCheetah-6x1]\nseeds: 1\n")
    results = tmp_path / "results"
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}"}
    args = ["sweep", str(sweep), "--executor", "slurm", "--results-dir", str(results)]
    done = run_madpo(args, env=env, timeout=120)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(
        "madpo: error: the slurm executor cannot reach a Slurm controller: `scontrol ping`"
    )
    assert "Could not establish a configuration source" in lines[0]
    assert not results.exists()
