"""The quick commands start without the learning and reporting stack: no torch, MuJoCo, Hydra, pandas or
matplotlib is imported by `madpo --help`, `--version`, `status`, `ls` or `envs` (benchmarks/bench_startup.py
times them)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import madpo

HEAVY = ("torch", "mujoco", "hydra", "omegaconf", "pandas", "matplotlib", "rliable", "gymnasium", "scipy")

# Runs the command line as the `madpo` script does (harness.entry) in a fresh interpreter, then prints which
# heavy modules it had imported.
PROBE = """
import json, sys
args, heavy = json.loads(sys.argv[1]), set(json.loads(sys.argv[2]))
from harness.entry import main
sys.argv = ["madpo", *args]
try:
    main()
except SystemExit:
    pass
print(json.dumps(sorted({m.split(".")[0] for m in sys.modules} & heavy)))
"""


def heavy_imports(args: list[str], cwd: Path) -> tuple[list[str], str]:
    proc = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(args), json.dumps(HEAVY)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
    )
    lines = proc.stdout.strip().splitlines()
    assert lines, proc.stderr
    return json.loads(lines[-1]), proc.stdout + proc.stderr


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A results directory with one sweep of one pending cell, for status and ls to read."""
    root = tmp_path_factory.mktemp("startup")
    cell = root / "results" / "demo" / "happo_HalfCheetah-6x1_s1_0123456789ab"
    cell.mkdir(parents=True)
    (root / "results" / "demo" / "sweep.yaml").write_text("name: demo\n")
    state = {"cell_id": cell.name, "algo": "happo", "env": "HalfCheetah-6x1", "seed": 1, "status": "pending"}
    (cell / "state.json").write_text(json.dumps({**state, "attempts": 0, "total_steps": 1000}))
    return root


@pytest.mark.parametrize(
    "args",
    [["--help"], ["-h"], ["--version"], ["status", "demo"], ["ls"], ["envs"], ["sweep", "--help"]],
    ids=lambda a: " ".join(a),
)
def test_quick_commands_import_no_heavy_module(args: list[str], results: Path) -> None:
    imported, output = heavy_imports(args, results)
    assert imported == [], output
    assert "Traceback" not in output, output


@pytest.mark.parametrize(
    "args", [["--help"], ["status", "demo"], ["status", "nope"], ["ls"], ["envs"]], ids=lambda a: " ".join(a)
)
def test_quick_commands_print_without_rich(args: list[str], results: Path) -> None:
    # rich's console and table stack is ~0.1 s of the 0.3 s goal; these print through click (Typer's own)
    proc = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(args), json.dumps(["rich"])],
        capture_output=True,
        text=True,
        cwd=results,
        timeout=120,
    )
    assert proc.stdout.strip().splitlines()[-1] == "[]", proc.stdout + proc.stderr


def test_the_probe_sees_heavy_imports_where_there_are_some(results: Path) -> None:
    # `madpo train` with a bad override composes a config (Hydra) before refusing it
    imported, output = heavy_imports(["train", "algo=nope"], results)
    assert "hydra" in imported, output


def test_version_answers_before_the_command_line_loads(results: Path) -> None:
    imported, output = heavy_imports(["--version"], results)
    assert output.splitlines()[0] == f"madpo {madpo.__version__}"
    code = "import sys; sys.argv = ['madpo', '--version']; from harness.entry import main; main(); " + (
        "print(sorted(m for m in ('typer', 'rich', 'harness.cli') if m in sys.modules))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.stdout.splitlines() == [f"madpo {madpo.__version__}", "[]"], proc.stderr
    # any other arguments go to the command line, which answers --version the same way among them
    proc = subprocess.run(
        [sys.executable, "-c", "import sys; sys.argv = ['madpo', '--version', 'ls']; "
         "from harness.entry import main; main()"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.stdout.strip() == f"madpo {madpo.__version__}", proc.stderr
