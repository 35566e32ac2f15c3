"""The `madpo` script. `madpo --version` is answered before the command line (Typer and every command's
module) loads: that alone costs more than the version's 0.3 s start-up goal allows on a slow machine."""

from __future__ import annotations

import sys


def main() -> None:
    if sys.argv[1:] == ["--version"]:
        import madpo  # its package module holds only the version

        print(f"madpo {madpo.__version__}")
        return
    from harness.cli import main as cli_main

    cli_main()
