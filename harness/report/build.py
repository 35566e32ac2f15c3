"""Build reports/<name>/ from the runs of one or more sweeps: figures, tables and index.md.

Which studies appear is decided from the data: the main comparison uses the runs with no
algorithm overrides; a study of one MADPO setting (incentive, lambda, sigma, update order) appears
when some MADPO runs override that setting and at least two values are present (runs with the
default count as the default value).

This module checks the options, loads the sweeps, runs the sections (harness/report/sections/) in
order on one ReportContext, writes index.md and moves the finished report into place.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from harness import slices
from harness.report import EXPORT_FORMATS
from harness.report.context import (
    FINAL,
    GRID_POINTS,
    RETURNS,
    ReportContext,
    ReportError,
    ReportOptions,
    ReportResult,
)
from harness.report.curves import METRICS
from harness.report.marl_eval import FILE_NAME as MARL_EVAL_FILE
from harness.report.marl_eval import MarlEvalError, write_marl_eval
from harness.report.normalize import MODES
from harness.report.runs import ReportData, ReportDataError, load_sweeps
from harness.report.sections.coverage import coverage
from harness.report.sections.curves import iqm_curves, per_task_curves
from harness.report.sections.final_scores import final_scores
from harness.report.sections.incentive import incentive
from harness.report.sections.paired import paired
from harness.report.sections.studies import studies
from harness.report.sections.wall_time import wall_time
from harness.sweep import MAX_NAME_LENGTH, NAME_RE

__all__ = ["ReportError", "ReportOptions", "ReportResult", "build_report"]

REPORT_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]*\Z")  # sweep names joined by '+'


def _check(options: ReportOptions) -> None:
    if options.normalize not in MODES:
        raise ReportError(f"--normalize {options.normalize!r}: must be one of {', '.join(MODES)}")
    if options.metric not in METRICS:
        raise ReportError(f"--metric {options.metric!r}: must be one of {', '.join(METRICS)}")
    if options.export is not None and options.export not in EXPORT_FORMATS:
        raise ReportError(f"--export {options.export!r}: must be one of {', '.join(EXPORT_FORMATS)}")
    if options.reps is not None and options.reps < 1:
        raise ReportError(f"--reps {options.reps}: must be a positive integer")
    if options.name is not None and (not REPORT_NAME_RE.match(options.name) or len(options.name) > 200):
        raise ReportError(f"--name {options.name!r}: must be a plain directory name (letters, digits, . _ -)")
    try:
        slices.parse(options.only)  # before anything is read
    except slices.SliceError as exc:
        raise ReportError(str(exc)) from None
    for sweep in options.sweeps:
        # a sweep is a directory directly under --results-dir: '../x' or '/x' would read elsewhere
        if not NAME_RE.match(sweep) or len(sweep) > MAX_NAME_LENGTH:
            raise ReportError(
                f"sweep {sweep!r}: not a sweep name; give the name of a directory directly under "
                f"--results-dir ({options.results_dir})"
            )


def build_report(options: ReportOptions, echo: Callable[[str], None] = lambda _: None) -> ReportResult:
    """Read the sweeps, compute every study the data allows, and write reports/<name>/ in one piece.

    The report is built in a temporary directory beside the target and moved into place at the end, so
    a failure leaves an earlier report of the same name untouched."""
    started = time.perf_counter()
    _check(options)
    try:
        data = load_sweeps(options.results_dir, options.sweeps, options.only)
    except ReportDataError as exc:
        raise ReportError(str(exc)) from None
    echo(f"read {len(data.runs)} runs ({len(data.tidy)} tidy rows) in {time.perf_counter() - started:.1f} s")
    if options.strict and data.missing:
        raise ReportError(
            f"--strict: {len(data.missing)} cells have no complete result, e.g. {data.missing[0]}"
        )
    # the sweeps asked for, even one whose cells all are another's (counted once) or that has no runs yet;
    # without names, every sweep that has runs
    sweeps = sorted(set(options.sweeps)) or sorted({r.sweep for r in data.runs})
    name = options.name or "+".join(sweeps) + _slice_suffix(options.only)
    target = Path(options.reports_dir) / name
    previous = _exit_on_sigterm()  # so that a SIGTERM, too, removes the hidden work directory below
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f".{name}.", dir=target.parent))
        # mkdtemp makes it 0700; a report is for colleagues, so give it the mode mkdir would
        os.chmod(work, 0o777 & ~_umask())
    except OSError as exc:
        _restore_sigterm(previous)
        raise ReportError(
            f"{exc.filename or target.parent}: cannot write the report ({exc.strerror}); "
            "choose a writable --reports-dir"
        ) from None
    try:
        ctx = ReportContext(options, data, work)
        per_task_curves(ctx)
        if options.iqm:
            iqm_curves(ctx)
        final_scores(ctx)
        paired(ctx)
        studies(ctx)
        incentive(ctx)
        wall_time(ctx)
        coverage(ctx)
        result = ctx.result
        if options.export == "marl-eval":
            try:
                write_marl_eval(work / MARL_EVAL_FILE, ctx.curves.values(), ctx.arm, ctx.final)
            except MarlEvalError as exc:
                raise ReportError(str(exc)) from None
            ctx.save_file(
                MARL_EVAL_FILE, "every run's return curve in marl-eval's JSON (`--export marl-eval`)"
            )
        elif options.export:
            export = work / f"tidy.{options.export}"
            if options.export == "csv":
                data.tidy.to_csv(export, index=False)
            else:
                data.tidy.to_parquet(export, index=False)
            ctx.save_file(export.name, f"every logged record as one tidy table (`--export {options.export}`)")
        result.seconds = time.perf_counter() - started
        _write_index(work, options, data, ctx, name)
        if target.exists():
            old = target.with_name(f".{name}.old")
            shutil.rmtree(old, ignore_errors=True)
            target.rename(old)
            work.rename(target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            work.rename(target)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        if target.with_name(f".{name}.old").exists() and not target.exists():
            target.with_name(f".{name}.old").rename(target)  # stopped between the two renames
        raise
    finally:
        _restore_sigterm(previous)
    result.directory = target
    return result


def _exit_on_sigterm() -> Any:
    """Turn SIGTERM into SystemExit while a report is built (main thread only); the previous handler."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _raise_exit)


def _raise_exit(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def _restore_sigterm(previous: Any) -> None:
    if previous is not None:
        signal.signal(signal.SIGTERM, previous)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _slice_flags(only: list[str]) -> str:
    return " ".join(f"--only {item}" for item in only)


def _slice_suffix(only: list[str]) -> str:
    """A sliced report's default name follows the sweeps' (answer.only-env-Ant-2x4), so that it never
    replaces the whole sweep's report; a long slice is named by a hash."""
    if not only:
        return ""
    text = "_".join(re.sub(r"[^A-Za-z0-9.+-]+", "-", item.replace(" ", "")) for item in only)
    if len(text) > 80:
        text = hashlib.sha1(" ".join(only).encode()).hexdigest()[:10]
    return f".only-{text}"


def _write_index(out: Path, options: ReportOptions, data: ReportData, ctx: ReportContext, name: str) -> None:
    result = ctx.result
    per_cell: dict[tuple[str, str], int] = {}
    for r in data.runs:
        key = (ctx.arm(r), r.scenario)
        per_cell[key] = per_cell.get(key, 0) + (r.key in ctx.curves)
    counts = sorted(per_cell.values())
    with_returns = sum(counts)
    lines = [
        f"# Report: {name}",
        "",
        f"- Sweeps: {', '.join(sorted({r.sweep for r in data.runs}))} (results dir `{options.results_dir}`)",
        *(
            [f"- Slice: `{_slice_flags(options.only)}`: the sweeps' other cells are left out"]
            if options.only
            else []
        ),
        f"- Runs: {len(data.runs)} in {len(per_cell)} cells (algorithm x task x overrides), {with_returns} "
        "with returns; runs with returns per cell: " + (f"{counts[0]}-{counts[-1]}" if counts else "0"),
        f"- Normalisation: {ctx.normalizer.label}",
        "- Bootstrap: stratified over runs within each task (rliable's resampling), 95% percentile "
        f"intervals, seed {options.seed}; reps: {ctx.reps.describe()}",
        f"- Returns: {RETURNS[options.metric]} (`--metric {options.metric}`)",
        f"- Step grid: {GRID_POINTS} points, runs interpolated only inside their own step range; final "
        f"score: {FINAL[options.metric]}",
        f"- Built in {result.seconds:.1f} s by `madpo report`",
        "",
    ]
    for title, items in (
        ("In brief", ctx.summary),
        ("Warnings", result.warnings),
        ("Missing or unfinished cells", result.missing),
        ("Recovered logs (damaged or unfinished; their complete part is used)", result.problems),
        ("Runs left out", data.left_out),
    ):
        if items:
            lines += [f"## {title}", ""] + [f"- {item}" for item in items] + [""]
    lines += ["## Figures and tables", ""] + ctx.sections
    if ctx.files:
        lines += ["## Other files", "", *ctx.files, ""]
    (out / "index.md").write_text("\n".join(lines))
