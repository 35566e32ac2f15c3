"""The command line's own options: -h beside --help on every command, and --version."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

import madpo
from harness.cli import app


def test_version_prints_the_package_version() -> None:
    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.stdout.strip() == f"madpo {madpo.__version__}"


@pytest.mark.parametrize("command", [[], ["sweep"], ["train"], ["report"], ["status"], ["ls"], ["envs"]])
def test_dash_h_is_help_on_every_command(command: list[str]) -> None:
    short = CliRunner().invoke(app, [*command, "-h"])
    long = CliRunner().invoke(app, [*command, "--help"])
    assert short.exit_code == 0 and long.exit_code == 0
    assert short.stdout == long.stdout
    assert "Usage: madpo" in short.stdout
