"""The report's edges: every title fits inside its figure, no panel is drawn twice, every file written is
named (index.md, the command's output), the default name of a multi-sweep report is the one -h gives, and
a warning about the default --main arm only when it was asked for."""

from __future__ import annotations

from pathlib import Path

import pytest
from matplotlib.figure import Figure
from synthetic_sweeps import write_run
from typer.testing import CliRunner

from harness.cli import app
from harness.report import figures
from harness.report.build import ReportOptions, build_report

TASK = "HalfCheetah-6x1"
LONG = {"algo.incentive": "kl", "algo.order": "specialization", "algo.lam": 0.2, "algo.sigma": 30.0}


def _titles_outside(fig: Figure) -> list[str]:
    """The titles (suptitle, each visible panel's) that reach outside the figure, once it is drawn."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    texts = [fig._suptitle] if fig._suptitle is not None else []
    texts += [ax.title for ax in fig.axes if ax.get_visible()]
    box = fig.bbox
    outside = []
    for text in texts:
        if not text.get_text():
            continue
        extent = text.get_window_extent(renderer)
        if not (
            extent.x0 >= box.x0 - 0.5
            and extent.x1 <= box.x1 + 0.5
            and extent.y0 >= box.y0 - 0.5
            and extent.y1 <= box.y1 + 0.5
        ):
            outside.append(text.get_text())
    return outside


@pytest.fixture
def title_check(monkeypatch: pytest.MonkeyPatch) -> dict[str, list[str]]:
    """Every figure the report saves, checked as it is saved: stem -> its titles outside the figure."""
    checked: dict[str, list[str]] = {}
    save = figures.save

    def checking_save(fig: Figure, stem: str, directory: Path) -> list[str]:
        checked[stem] = _titles_outside(fig)
        checked.setdefault("_wrapped", []).extend(
            t.get_text()
            for t in [fig._suptitle, *(ax.title for ax in fig.axes)]
            if t and "\n" in t.get_text()
        )
        return save(fig, stem, directory)

    monkeypatch.setattr(figures, "save", checking_save)
    return checked


def test_every_title_fits_inside_its_figure(tmp_path: Path, title_check: dict[str, list[str]]) -> None:
    from test_report_incentive import _context

    from harness.report.sections.incentive import incentive

    results = tmp_path / "results"
    for task in ("Ant-4x2", TASK):
        for seed in (1, 2):
            write_run(results / "s", "happo", task, seed, 10)
            write_run(results / "s", "mappo", task, seed, 10)
            for lam in (0.0, 1.0):
                write_run(results / "s", "madpo", task, seed, 10, overrides={"algo.lam": lam})
            for incentive_kind in ("cs", "kl"):
                write_run(
                    results / "s", "madpo", task, seed, 10, overrides={"algo.incentive": incentive_kind}
                )
            # arms with long labels, and budgets that differ (each arm's label says its budget too)
            write_run(results / "s", "madpo", task, seed, 10, overrides={**LONG, "algo.clip": 0.25})
            write_run(results / "s", "happo", task, seed, 5, overrides={"budget.total_steps": 20000})
    options = ReportOptions(["s"], iqm=True, reps=20, results_dir=results, reports_dir=tmp_path / "reports")
    result = build_report(options, echo=lambda _: None)
    # the incentive section's figure, from runs with incentive telemetry
    incentive(
        _context(tmp_path, {1000.0: (0.001, 1e-4, 0.01), 3.0: (2.0, 0.5, 0.01), 30.0: (0.1, 0.01, 0.0)})
    )
    stems = set(title_check) - {"_wrapped"}
    assert {"fig2_task_curves", "fig4_iqm", "fig_aggregates", "fig_improvement", "fig_profiles"} <= stems
    assert {"fig_paired", "fig5_incentive_final", "fig6_lambda_curves", "incentive_strength"} <= stems
    assert {stem: outside for stem, outside in title_check.items() if stem != "_wrapped" and outside} == {}
    # the long arm labels were wrapped to fit, not cut; the figure's summary gives them unwrapped
    assert title_check["_wrapped"]
    assert any(
        "clip=0.25" in panel and "\n" not in panel for panel in result.contents["fig_paired"]["panels"]
    )


def test_a_title_longer_than_its_figure_is_wrapped_into_it() -> None:
    panel = figures.LogPanel(TASK, "effect", {"MADPO σ=3": ([1.0, 2.0], [0.1, 0.2])})
    fig = figures.log_figure(
        [panel], "Incentive strength: median over runs of " + "every arm and scenario " * 6
    )
    assert _titles_outside(fig) == [] and "\n" in fig._suptitle.get_text()


@pytest.mark.parametrize(
    ("tasks", "panels"),
    [
        ([TASK], ["All MA-MuJoCo (1 task)"]),
        ([TASK, "HalfCheetah-2x3"], ["All MA-MuJoCo (2 tasks)"]),
        ([TASK, "Ant-4x2"], ["All MA-MuJoCo (2 tasks)", "Ant (1 task)", "HalfCheetah (1 task)"]),
    ],
)
def test_fig4_draws_a_group_of_tasks_once(tmp_path: Path, tasks: list[str], panels: list[str]) -> None:
    results = tmp_path / "results"
    for task in tasks:
        for algo in ("happo", "madpo"):
            for seed in (1, 2):
                write_run(results / "one", algo, task, seed, 8)
    options = ReportOptions(["one"], iqm=True, reps=20, results_dir=results, reports_dir=tmp_path / "reports")
    assert build_report(options).contents["fig4_iqm"]["panels"] == panels


def _sweep(results: Path, name: str, algos: tuple[str, ...] = ("happo", "madpo")) -> None:
    for algo in algos:
        for seed in (1, 2):
            write_run(results / name, algo, TASK, seed, 8)


@pytest.mark.parametrize("export", ["marl-eval", "csv"])
def test_every_file_the_report_writes_is_named(tmp_path: Path, export: str) -> None:
    results, reports = tmp_path / "results", tmp_path / "reports"
    _sweep(results, "s")
    args = ["report", "s", "--reps", "20", "--export", export]
    result = CliRunner().invoke(app, [*args, "--results-dir", str(results), "--reports-dir", str(reports)])
    assert result.exit_code == 0, result.output
    out = reports / "s"
    index = (out / "index.md").read_text()
    written = sorted(p.name for p in out.iterdir())
    assert [name for name in written if name != "index.md" and f"]({name})" not in index] == []
    # the command's output: index.md, the count of figures and tables, the other files by name
    said = " ".join(result.output.split())
    assert f"{out}/index.md" in said
    others = [n for n in written if n.rsplit(".", 1)[1] not in ("png", "pdf", "md", "tex", "csv")]
    others += ["coverage_curves.csv"] + (["tidy.csv"] if export == "csv" else [])
    assert others and all(name in said for name in others), said
    assert ("marl_eval.json" in written) == (export == "marl-eval")


def test_a_multi_sweep_report_is_named_as_the_help_says(tmp_path: Path) -> None:
    results, reports = tmp_path / "results", tmp_path / "reports"
    _sweep(results, "a")
    _sweep(results, "b")  # the same cells as a's: counted once, under a
    cli = CliRunner()
    result = cli.invoke(
        app,
        ["report", "b", "a", "--reps", "20", "--results-dir", str(results), "--reports-dir", str(reports)],
    )
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in reports.iterdir()) == ["a+b"]
    assert "a+b" in " ".join(cli.invoke(app, ["report", "--help"], env={"COLUMNS": "200"}).output.split())


def test_the_default_main_arm_missing_is_no_warning_but_an_asked_one_is(tmp_path: Path) -> None:
    results, reports = tmp_path / "results", tmp_path / "reports"
    _sweep(results, "base", ("happo", "mappo"))
    args = ["report", "base", "--reps", "20", "--results-dir", str(results), "--reports-dir", str(reports)]
    quiet = CliRunner().invoke(app, args)
    assert quiet.exit_code == 0, quiet.output
    assert "--main" not in quiet.output and "matches no arm" not in quiet.output
    asked = CliRunner().invoke(app, [*args, "--main", "madpo"])
    assert asked.exit_code == 0, asked.output
    assert "--main madpo matches no arm" in " ".join(asked.output.split())
    picked = CliRunner().invoke(app, [*args, "--main", "mappo"])  # an arm that is there: compared
    assert picked.exit_code == 0 and (reports / "base" / "table_improvement.csv").exists()
