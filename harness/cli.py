"""The `madpo` command line: the app, its root options, and the registration of every command.

Each command lives in harness/commands/<name>.py as a plain function; it parses its arguments and calls a
library function, holding no logic itself. The command modules import only light modules at start-up
(the learning and reporting stack loads inside the commands that need it, see tests/test_startup.py).
"""

from __future__ import annotations

from typing import Annotated

import typer

import madpo
from harness.commands.envs import envs
from harness.commands.eval import eval_run
from harness.commands.export import export_app
from harness.commands.ls import ls_command
from harness.commands.report import report
from harness.commands.status import status_command
from harness.commands.sweep import sweep_command
from harness.commands.train import train

app = typer.Typer(
    name="madpo",
    help="MADPO and its baselines on Multi-Agent MuJoCo: train runs, sweep grids, build reports.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    # Plain help: Typer's rich panels import rich's markdown and table stack (~0.1 s at every --help).
    rich_markup_mode=None,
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


# `madpo --help` lists the commands in this order, then the groups.
app.command("envs")(envs)
app.command("eval")(eval_run)
app.command("ls")(ls_command)
app.command("report")(report)
app.command("status")(status_command)
app.command("sweep")(sweep_command)
app.command("train")(train)
app.add_typer(export_app, name="export")


def main() -> None:
    from madpo.plugins import PluginError  # the standard library only

    try:
        app()
    except PluginError as exc:  # from whichever command first looked a scenario or algorithm up
        typer.echo(f"madpo: error: {exc}", err=True)
        raise SystemExit(2) from None
