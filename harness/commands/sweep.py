"""`madpo sweep sweeps/x.yaml`: run a sweep's grid, resumably, with a live view."""

from __future__ import annotations

import dataclasses
import shlex
import signal
import time
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Annotated

import typer

from harness.completion import complete_budget, complete_sweep_file
from harness.console import console, echo, fail, fail_unwritable, fitted_table, terminal_width

if TYPE_CHECKING:
    from harness import sweep as sweeps
    from harness.progress import SweepSnapshot


def _interrupt_on_sigterm(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def sweep_command(
    path: Annotated[
        Path,
        typer.Argument(help="The sweep file, e.g. sweeps/smoke.yaml", autocompletion=complete_sweep_file),
    ],
    workers: Annotated[
        int | None,
        typer.Option(min=1, help="Local worker processes (default: the sweep's, else the number of cores)"),
    ] = None,
    executor: Annotated[
        str, typer.Option(help="Where cells run: local (worker processes), slurm (submitit) or inprocess")
    ] = "local",
    budget: Annotated[
        str | None,
        typer.Option(help="Budget profile instead of the sweep's own", autocompletion=complete_budget),
    ] = None,
    dry_run: Annotated[
        bool, typer.Option(help="Print the expanded grid and what is done; run nothing")
    ] = False,
    rerun_failed: Annotated[bool, typer.Option(help="Run failed cells again")] = False,
    replace_grid: Annotated[
        bool,
        typer.Option(
            help="Replace the grid recorded for the sweep's name when this file's grid leaves cells of it "
            "out (its done cells stay listed)"
        ),
    ] = False,
    results_dir: Annotated[Path, typer.Option(help="Where sweeps keep their cells")] = Path("results"),
    detach: Annotated[
        bool, typer.Option(help="Return after submitting (executors whose jobs outlive this command)")
    ] = False,
    tensorboard: Annotated[
        bool, typer.Option(help="Also write TensorBoard events beside each cell's run.mcap as it runs")
    ] = False,
    wandb: Annotated[
        bool,
        typer.Option(
            help="Also log each cell to its own Weights & Biases run, named by its cell id and grouped by "
            "the sweep (offline, for `wandb sync`, when W&B cannot be reached)"
        ),
    ] = False,
    only: Annotated[
        list[str] | None,
        typer.Option(
            metavar="KEY=VALUES",
            help="Run only the cells with one of these values of algo, env, grid or seed, e.g. "
            "--only env=HalfCheetah-2x3,HalfCheetah-6x1 (repeat for several keys; every one must "
            "match); the rest of the grid stays recorded and runs later",
        ),
    ] = None,
) -> None:
    """Run every cell of a sweep: done cells are skipped, interrupted ones resume from their checkpoint."""
    from harness import sweep as sweeps  # Hydra and the config tree: only for the commands that compose
    from harness.executors import EXECUTORS, ExecutorError, make_executor
    from harness.progress import LiveView, format_duration, read_snapshot, summary_line, sweep_outcome
    from harness.runstate import RunStateError

    if executor not in EXECUTORS:
        fail(f"--executor {executor!r}: unknown executor; valid executors: {', '.join(EXECUTORS)}")
    try:
        spec = sweeps.load_sweep(path, budget)
        cells = sweeps.expand(spec)
        selected = sweeps.select_cells(cells, only) if only else cells
    except sweeps.SweepError as exc:
        fail(str(exc))
    root = sweeps.sweep_dir(results_dir, spec.name)
    if dry_run:
        _print_grid(selected, root, rerun_failed)
        return
    settings = dataclasses.replace(spec.executor, workers=workers or spec.executor.workers)
    if wandb:
        from harness.wandb_log import WandbUnavailable, check_installed

        try:
            check_installed()  # here, in one line, rather than in every cell
        except WandbUnavailable as exc:
            fail(str(exc))
    try:
        runner = make_executor(executor, settings, tensorboard=tensorboard, wandb=wandb)
    except ExecutorError as exc:
        fail(str(exc))
    if detach and not runner.detached:
        fail(f"--detach: the {executor!r} executor runs cells in this process's workers; it cannot detach")
    try:
        chosen = {cell.cell_id for cell in selected} if only else None
        plans = sweeps.prepare(
            spec, cells, results_dir, rerun_failed, replace_grid=replace_grid, rerun_only=chosen
        )
    except (sweeps.SweepError, RunStateError) as exc:  # RunStateError: a linked cell directory or lock
        fail(str(exc))
    except OSError as exc:
        fail_unwritable(exc, root, "--results-dir")
    if chosen is not None:  # the whole grid is prepared and recorded; only the selection runs now
        plans = [plan for plan in plans if plan.cell.cell_id in chosen]
    to_run = [plan for plan in plans if plan.action != "skip"]
    console.print(
        f"sweep {spec.name}: {len(plans)} cells"
        + (f" (--only: {len(plans)} of {len(cells)})" if only else "")
        + f", {len(to_run)} to run "
        f"({sum(p.action == 'resume' for p in to_run)} resuming), results in {root}",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    if detach:
        try:
            jobs = runner.map_cells([plan.cell_dir for plan in to_run])
        except ExecutorError as exc:
            fail(str(exc))
        job_ids = [str(job.job_id) for job in jobs if getattr(job, "job_id", None)]
        ids = f" (jobs {', '.join(job_ids)})" if job_ids else ""
        console.print(
            f"submitted {len(jobs)} cells{ids}; follow them with: madpo status {spec.name}",
            markup=False,
            soft_wrap=True,
        )
        return
    previous = signal.signal(signal.SIGTERM, _interrupt_on_sigterm)
    started = time.monotonic()
    try:
        with LiveView(root, console.get()) as view:
            sweeps.run_cells(plans, runner, on_tick=view.tick)
    except ExecutorError as exc:
        fail(str(exc))  # e.g. a submission the cluster refused; the cells stay resumable
    except KeyboardInterrupt:
        console.print(
            "interrupted: every unfinished cell is resumable; run the same command again "
            f"({summary_line(_slice_of(read_snapshot(root), plans) if only else read_snapshot(root))})",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
        raise typer.Exit(130) from None
    finally:
        signal.signal(signal.SIGTERM, previous)
    report = (
        f"madpo report {spec.name}"
        + ("" if results_dir == Path("results") else f" --results-dir {results_dir}")
        + "".join(f" --only {shlex.quote(item)}" for item in only or [])
    )
    # Exit 0 only when every cell is done; otherwise count what is not, with the reasons.
    snapshot = read_snapshot(root)
    if only:  # the exit code and the counts speak of the cells this call was asked to run
        snapshot = _slice_of(snapshot, plans)
    lines, code = sweep_outcome(snapshot, format_duration(time.monotonic() - started), report)
    if only:
        lines.append(f"--only ran {len(plans)} of the grid's {len(cells)} cells; the others are untouched")
    for line in lines:
        console.print(line, markup=False, highlight=False, soft_wrap=True)
    if code:
        raise typer.Exit(code)


def _slice_of(snapshot: SweepSnapshot, plans: list[sweeps.CellPlan]) -> SweepSnapshot:
    """The snapshot's rows and damaged records of the planned cells only."""
    dirs = {plan.cell_dir.name for plan in plans}
    return dataclasses.replace(
        snapshot,
        rows=[row for row in snapshot.rows if row.cell_id in dirs],
        damaged=[line for line in snapshot.damaged if any(name in line for name in dirs)],
    )


def _print_grid(cells: list[sweeps.Cell], root: Path, rerun_failed: bool) -> None:
    from harness import sweep as sweeps

    varying = sorted({key for cell in cells for key in cell.overrides if _varies(cells, key)})
    grids = any(cell.grid for cell in cells)
    header = ["cell", *(["grid"] if grids else []), "algo", "env", "seed", *varying, "status"]
    counts: dict[str, int] = {}
    rows = []
    older = sweeps.upgraded_cells(cells, root)  # adopted under today's ids when the sweep runs
    for cell in cells:
        status = sweeps.cell_status_on_disk(older.get(cell.cell_id, root / cell.cell_id))
        counts[status] = counts.get(status, 0) + 1
        rows.append(
            [
                cell.cell_id,
                *([cell.grid or ""] if grids else []),
                cell.algo,
                cell.env,
                str(cell.seed),
                *(str(cell.overrides.get(key, "")) for key in varying),
                status,
            ]
        )
    # algo, env and seed are also in the cell id, so a narrow terminal loses them first
    optional = ["algo", "env", "seed", *(["grid"] if grids else [])]
    for line in fitted_table(header, rows, terminal_width(), optional=optional, right=["seed"]):
        echo(line)  # a table wider than the terminal runs over, never cut
    will_run = sum(n for s, n in counts.items() if s in ("new", "pending", "interrupted"))
    will_run += counts.get("failed", 0) if rerun_failed else 0
    described = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
    console.print(
        f"{len(cells)} cells ({described}); a run would start or resume {will_run}",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )


def _varies(cells: list[sweeps.Cell], key: str) -> bool:
    return len({repr(cell.overrides.get(key)) for cell in cells}) > 1
