"""`madpo export tensorboard PATH`: finished (or interrupted) run logs as TensorBoard event files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from harness.console import console, fail

export_app = typer.Typer(
    help="Convert run logs for other tools.", no_args_is_help=True, rich_markup_mode=None
)


@export_app.command("tensorboard")
def export_tensorboard(
    path: Annotated[Path, typer.Argument(help="A results directory, a sweep under it, or one run directory")],
) -> None:
    """Write each run.mcap under PATH as TensorBoard events in its run directory's tensorboard/."""
    from harness import runstate
    from harness.runlog import RunLogError
    from harness.tensorboard import export_log

    if not path.is_dir():
        fail(f"{path}: not a directory; give a results directory, a sweep or a run directory")
    logs = sorted(path.rglob(runstate.LOG_FILE))
    if not logs:
        fail(f"{path}: no {runstate.LOG_FILE} under it")
    skipped = []
    for log in logs:
        if runstate.is_locked(log.parent):  # its events would be replaced under a live writer
            skipped.append(f"{log.parent}: still running (watch it live with --tensorboard)")
            continue
        try:
            export_log(log)
        except RunLogError as exc:
            skipped.append(str(exc))
        except OSError as exc:
            fail(f"{exc.filename or log.parent}: cannot write ({exc.strerror or exc})")
    for line in skipped:
        console.print(f"madpo: skipped: {line}", markup=False, highlight=False, soft_wrap=True)
    console.print(
        f"wrote TensorBoard events for {len(logs) - len(skipped)} of {len(logs)} runs; view them with: "
        f"tensorboard --logdir {path}",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
