"""The command line's own options: -h beside --help on every command, --version; and its command list."""

from __future__ import annotations

import pkgutil

import pytest
from typer.testing import CliRunner

import harness.commands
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


def test_every_command_module_is_registered_on_the_app() -> None:
    # cli.py lists the commands by hand (the modules do not import it), so a new module must be added there.
    groups = [group.typer_instance for group in app.registered_groups]
    commands = [*app.registered_commands, *(c for g in groups for c in g.registered_commands)]
    registered = {command.callback.__module__ for command in commands}
    modules = {f"harness.commands.{m.name}" for m in pkgutil.iter_modules(harness.commands.__path__)}
    assert registered == modules


def test_sweep_help_names_every_executor() -> None:
    from harness.executors import EXECUTORS  # the help text names them without importing the executors

    result = CliRunner().invoke(app, ["sweep", "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert all(name in result.output for name in EXECUTORS), result.output
