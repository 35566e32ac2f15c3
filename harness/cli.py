"""The `madpo` command line. Each command lives in harness/commands/<name>.py and registers on `app`.

A command parses its arguments and calls a library function; it holds no logic itself.
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import Annotated

import typer

import harness.commands
import madpo

app = typer.Typer(
    name="madpo",
    help="MADPO and its baselines on Multi-Agent MuJoCo: train runs, sweep grids, build reports.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"madpo {madpo.__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print madpo's version and exit"
        ),
    ] = False,
) -> None:
    """MADPO and its baselines on Multi-Agent MuJoCo: train runs, sweep grids, build reports."""


# Every module in harness/commands registers its commands on `app` when imported.
for _module in pkgutil.iter_modules(harness.commands.__path__):
    importlib.import_module(f"harness.commands.{_module.name}")


def main() -> None:
    app()
