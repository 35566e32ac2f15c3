"""Run the `madpo` command line in a fresh Python process, as a user's shell would."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CLI_CODE = "import sys; from harness.cli import main; sys.argv = ['madpo', *sys.argv[1:]]; main()"


def run_madpo(
    args: Sequence[str],
    prefix: Sequence[str] = (),
    env: Mapping[str, str] | None = None,
    timeout: float = 300,
) -> subprocess.CompletedProcess[str]:
    """`madpo ARGS` from the repository root; `prefix` wraps the interpreter (e.g. an unshare command)."""
    command = [*prefix, sys.executable, "-c", CLI_CODE, *args]
    return subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
