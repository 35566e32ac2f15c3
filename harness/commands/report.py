"""`madpo report`: figures and tables of the paper's evaluation from one or more sweeps' run logs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from harness.completion import complete_sweep_name
from harness.console import console, err_console, fail
from harness.report import EXPORT_FORMATS, NORMALIZATIONS


def report(
    sweeps: Annotated[
        list[str] | None,
        typer.Argument(help="Sweeps under --results-dir (default: all)", autocompletion=complete_sweep_name),
    ] = None,
    name: Annotated[
        str | None,
        typer.Option(help="Report directory name (default: the sweep names, sorted, joined by +: a+b)"),
    ] = None,
    iqm: Annotated[
        bool, typer.Option(help="Add the paper's Fig. 4: IQM of normalised return vs steps")
    ] = False,
    export: Annotated[
        str | None,
        typer.Option(
            help=f"Also write {' or '.join(EXPORT_FORMATS)}: the tidy table (csv, parquet) or "
            "marl-eval's JSON of the return curves (marl_eval.json)"
        ),
    ] = None,
    strict: Annotated[bool, typer.Option(help="Fail when any cell has no complete result")] = False,
    reps: Annotated[
        int | None, typer.Option(help="Bootstrap reps for every estimate (default: rliable's)")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of the bootstrap resampling")] = 0,
    normalize: Annotated[
        str, typer.Option(help=f"Score normalisation: {' or '.join(NORMALIZATIONS)}")
    ] = "reference",
    metric: Annotated[
        str,
        typer.Option(help="Returns to report: eval (deterministic evaluations) or train (training episodes)"),
    ] = "eval",
    reference: Annotated[
        list[str] | None,
        typer.Option(
            help="LABEL=FILE.csv: another code base's curves (columns scenario, seed, env_steps, "
            "train_return, eval_return) drawn beside the runs as algorithm LABEL; repeatable"
        ),
    ] = None,
    main: Annotated[
        list[str] | None,
        typer.Option(
            help="Arms the probability of improvement is computed for, by algorithm (madpo) or label "
            "('MADPO σ=30'); repeatable (default: madpo)"
        ),
    ] = None,
    baselines: Annotated[
        list[str] | None,
        typer.Option(
            help="Arms they are compared with, named the same way; repeatable (default: every other arm)"
        ),
    ] = None,
    only: Annotated[
        list[str] | None,
        typer.Option(
            metavar="KEY=VALUES",
            help="Report only the cells with one of these values of algo, env, grid or seed, e.g. a study's "
            "finished scenarios: --only env=HalfCheetah-2x3,HalfCheetah-6x1 (repeat for several keys)",
        ),
    ] = None,
    reference_scores: Annotated[
        Path | None,
        typer.Option(
            help="A file of random and reference returns of your own (as harness/reference_scores.json), "
            "read on top of the package's: its entries add scenarios or replace the package's"
        ),
    ] = None,
    results_dir: Annotated[Path, typer.Option(help="Where the sweeps are")] = Path("results"),
    reports_dir: Annotated[Path, typer.Option(help="Where reports are written")] = Path("reports"),
) -> None:
    """Build reports/<name>/: figures (PNG, PDF), tables (Markdown, LaTeX, CSV) and index.md."""
    from harness.report.build import ReportError, ReportOptions, build_report  # pandas, matplotlib, rliable

    references = []
    for item in reference or []:
        label, sep, file = item.partition("=")
        if not sep or not label.strip() or not file:
            fail(
                f"--reference {item!r}: give LABEL=FILE.csv, "
                "e.g. 'HARL HAPPO=docs/validation/harl_reference.csv'"
            )
        references.append((label.strip(), Path(file)))
    options = ReportOptions(
        sweeps=list(sweeps or []),
        name=name,
        iqm=iqm,
        export=export,
        strict=strict,
        reps=reps,
        seed=seed,
        normalize=normalize,
        metric=metric,
        results_dir=results_dir,
        reports_dir=reports_dir,
        references=references,
        main=list(main or []),  # empty: the default arms (madpo), and no word when there are none
        baselines=list(baselines or []),
        only=list(only or []),
    )
    if reference_scores is not None:
        from harness.report.normalize import NormalizationError, load_reference_scores

        if normalize == "minmax":  # any other value is refused as a --normalize value, below
            fail(f"--reference-scores {reference_scores}: only --normalize reference reads it")
        try:
            load_reference_scores(reference_scores)  # a bad file stops before any cell is read
        except NormalizationError as exc:
            fail(f"--reference-scores: {exc}")
        options.reference_scores = reference_scores
    try:
        result = build_report(options, echo=lambda line: console.print(line, markup=False, highlight=False))
    except ReportError as exc:
        fail(str(exc))
    for warning in result.warnings:
        err_console.print(f"madpo: warning: {warning}", markup=False, highlight=False, soft_wrap=True)
    if result.missing:
        err_console.print(
            f"madpo: warning: {len(result.missing)} cells missing or unfinished (listed in index.md)",
            markup=False,
            highlight=False,
        )
    for line in result.left_out:
        err_console.print(f"madpo: left out: {line}", markup=False, highlight=False, soft_wrap=True)
    for problem in result.problems:
        err_console.print(f"madpo: recovered: {problem}", markup=False, highlight=False, soft_wrap=True)
    # every file the report wrote: index.md names each; here the counts, and the other files by name
    others = f", {', '.join(result.files)}" if result.files else ""
    console.print(
        f"wrote {result.directory}/index.md: {len(result.figures) // 2} figures (PNG, PDF), "
        f"{len(result.tables) // 3} tables (Markdown, LaTeX, CSV){others} in {result.seconds:.1f} s",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
