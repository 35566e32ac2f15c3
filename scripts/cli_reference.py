"""Write docs/reference/cli.md from the command line's own help: `madpo --help` and every command's.

    .venv/bin/python scripts/cli_reference.py           # rewrite the page
    .venv/bin/python scripts/cli_reference.py --check   # exit 1 if the page differs from the help

Each command's section is its `--help` text as the command prints it at 100 columns, so the page says
exactly what the installed command says. tests/test_docs.py checks that the page names every command and
every option.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import typer.main
from typer.testing import CliRunner

from harness.cli import app

PAGE = Path(__file__).resolve().parent.parent / "docs" / "reference" / "cli.md"
WIDTH = 100

INTRO = """# Command line

Every command of `madpo`, as its `--help` prints it (this page is written by
`scripts/cli_reference.py`; run it again when a command changes). `madpo -h` and `madpo COMMAND -h`
print the same in a terminal; `madpo --version` prints the version. Configuration overrides
(`algo=madpo env=Ant-4x2 train.actor_lr=3e-4`) are described in [Configuration](config.md), sweep files
in [Your own sweep](../guides/sweep.md).

Every command that is given bad input (an unknown algorithm, scenario or key, a value out of range, a
malformed sweep file, a place it may not write to) stops with one line naming what is wrong and exit
status 2, before any work starts.
"""


def command_paths() -> list[list[str]]:
    """Every command's words, depth first in the order `madpo --help` lists them: [], [envs], ..."""
    paths: list[list[str]] = []

    def walk(command: object, words: list[str]) -> None:
        paths.append(words)
        for name, sub in getattr(command, "commands", {}).items():
            walk(sub, [*words, name])

    walk(typer.main.get_command(app), [])
    return paths


def help_text(words: list[str]) -> str:
    result = CliRunner().invoke(
        app, [*words, "--help"], prog_name="madpo", env={"COLUMNS": str(WIDTH)}, terminal_width=WIDTH
    )
    if result.exit_code != 0:
        raise SystemExit(f"madpo {' '.join(words)} --help exited {result.exit_code}: {result.output}")
    return result.output.rstrip() + "\n"


def page() -> str:
    parts = [INTRO]
    for words in command_paths():
        title = " ".join(["madpo", *words])
        parts.append(f"\n## `{title}`\n\n```text\n{help_text(words)}```\n")
    return "".join(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the page differs from the help")
    args = parser.parse_args()
    text = page()
    if args.check:
        if not PAGE.exists() or PAGE.read_text() != text:
            sys.exit(f"{PAGE} differs from the command line's help: run scripts/cli_reference.py")
        return
    PAGE.parent.mkdir(parents=True, exist_ok=True)
    PAGE.write_text(text)
    print(f"wrote {PAGE}")


if __name__ == "__main__":
    main()
