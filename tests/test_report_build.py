"""`madpo report` end to end on small synthetic sweeps: which figures and tables, what they show, and
the command line's errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from synthetic_sweeps import STEPS_PER_ITERATION, write_run
from typer.testing import CliRunner

from harness.cli import app
from harness.report import figures, stats
from harness.report.build import ReportError, ReportOptions, build_report
from harness.report.labels import label_of

ALGOS = ("madpo", "happo", "mappo")
TASKS = ("Ant-2x4", "HalfCheetah-6x1", "Walker2d-2x3", "Humanoid-17x1")
LEGEND = ["MADPO", "HAPPO", "MAPPO"]
REPS = 200


def _main_sweep(results: Path, iterations: int = 15) -> None:
    for algo in ALGOS:
        for task in TASKS:
            for seed in (1, 2):
                write_run(results / "main", algo, task, seed, iterations)


@pytest.fixture(scope="module")
def main_report(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("report")
    _main_sweep(root / "results")
    # One run stopped early: its curve still counts where it reaches, its final score is left out.
    write_run(root / "results" / "main", "happo", "Ant-2x4", 3, 8, budget_iterations=15, status="failed")
    options = ReportOptions(
        ["main"],
        iqm=True,
        reps=REPS,
        export="csv",
        results_dir=root / "results",
        reports_dir=root / "reports",
    )
    return build_report(options), root


def test_every_figure_renders_with_its_panels_and_legend(main_report) -> None:
    result, _ = main_report
    fig4 = result.contents["fig4_iqm"]
    assert fig4["panels"] == [
        "All MA-MuJoCo (4 tasks)",
        "Ant (1 task)",
        "HalfCheetah (1 task)",
        "Walker2d (1 task)",
    ]
    assert fig4["legend"] == LEGEND
    fig2 = result.contents["fig2_task_curves"]
    assert fig2["panels"] == list(TASKS) and fig2["legend"] == LEGEND
    # the run that failed part-way is drawn up to its failure and marked there, in its task and the IQMs
    assert fig2["failed_marks"] == [1, 0, 0, 0]
    assert fig4["failed_marks"] == [1, 1, 0, 0]
    assert result.contents["fig_aggregates"]["panels"] == list(stats.AGGREGATE_NAMES)
    assert result.contents["fig_improvement"]["panels"] == ["P(A > X)"]
    assert result.contents["fig_profiles"]["legend"] == LEGEND
    for stem, content in result.contents.items():
        assert all(n > 0 for n in content["artists"]), f"{stem} has an empty panel"
        for ext in ("png", "pdf"):
            assert (result.directory / f"{stem}.{ext}").stat().st_size > 5000
    # Each curve panel draws one line and one band per algorithm.
    assert fig4["artists"][0] >= 2 * len(ALGOS)


def test_tables_index_and_export(main_report) -> None:
    result, _ = main_report
    out = result.directory
    for stem in (
        "table_aggregates",
        "table_improvement",
        "table_final_returns",
        "table5_walltime",
        "table_runs",
    ):
        for ext in ("md", "tex", "csv"):
            assert (out / f"{stem}.{ext}").exists()
    aggregates = pd.read_csv(out / "table_aggregates.csv")
    assert aggregates["algorithm"].tolist() == LEGEND and set(stats.AGGREGATE_NAMES) <= set(
        aggregates.columns
    )
    # the CSVs hold numbers: each estimate as value, ci_low, ci_high (and n where a row counts runs)
    for name in stats.AGGREGATE_NAMES:
        value, low, high = (aggregates[f"{name}{s}"] for s in ("", "_ci_low", "_ci_high"))
        assert value.dtype == float and ((low <= value) & (value <= high)).all(), name
    assert (
        "IQM" in (out / "table_aggregates.md").read_text()
        and " [" in (out / "table_aggregates.md").read_text()
    )
    finals = pd.read_csv(out / "table_final_returns.csv")
    assert finals.loc[finals["task"] == "Ant-2x4", "HAPPO_n"].item() == 2  # the third run stopped early
    # every run's own final score: the per-task means are theirs, the run that stopped early has none
    runs = pd.read_csv(out / "table_run_scores.csv")
    happo_ant = runs[(runs["arm"] == "HAPPO") & (runs["task"] == "Ant-2x4")]
    assert len(happo_ant) == 3 and happo_ant["finished"].sum() == 2
    assert happo_ant["final score"].mean() == pytest.approx(
        finals.loc[finals["task"] == "Ant-2x4", "HAPPO"].item(), abs=0.06
    )
    assert runs.loc[runs["finished"], "normalised"].notna().all()
    assert finals["MADPO_n"].tolist() == [2, 2, 2, 2] and finals["MADPO"].dtype == float
    improvement = pd.read_csv(out / "table_improvement.csv")
    assert improvement["A"].tolist() == ["MADPO", "MADPO"] and improvement["X"].tolist() == ["HAPPO", "MAPPO"]
    p = improvement["P(A > X)"]
    low, high = improvement["P(A > X)_ci_low"], improvement["P(A > X)_ci_high"]
    assert ((low >= 0) & (low <= p) & (p <= high) & (high <= 1)).all()
    walltime = pd.read_csv(out / "table5_walltime.csv")
    # synthetic.STEPS_PER_SECOND: HAPPO 1000 steps/s -> 1e7 steps in 2h47m; MADPO at 900: 1.11x the time.
    # (steps_per_s carries 2 % noise per iteration, hence the tolerance)
    assert walltime.loc[walltime["task"] == "Ant-2x4", "HAPPO"].item().endswith("(1.00x)")
    assert walltime.loc[walltime["task"] == "Ant-2x4", "HAPPO"].item().startswith(("2h46m", "2h47m", "2h48m"))
    madpo_ratio = float(
        walltime.loc[walltime["task"] == "Ant-2x4", "MADPO"].item().split("(")[1].rstrip("x)")
    )
    assert madpo_ratio == pytest.approx(1000 / 900, abs=0.03)
    index = (out / "index.md").read_text()
    for name in result.figures:
        if name.endswith(".png"):
            assert f"]({name})" in index
    assert f"{REPS} for aggregate metrics" in index and "reference_scores.json v" in index
    assert "fewer than 5" in index  # 2 runs per cell
    assert "happo_Ant-2x4_s3 stopped at step 32000 of 60000" in index
    assert "status failed" in index
    tidy = pd.read_csv(out / "tidy.csv")
    assert tidy["cell"].nunique() == len(ALGOS) * len(TASKS) * 2 + 1
    coverage = pd.read_csv(out / "coverage_curves.csv")
    ant = coverage[(coverage["panel"] == "Ant-2x4") & (coverage["line"] == "HAPPO")]
    assert ant["runs"].iloc[0] == 3 and ant["runs"].iloc[-1] == 2  # the early stop is counted, then not


def test_studies_come_from_the_data(tmp_path: Path) -> None:
    results = tmp_path / "results"
    for task in ("Ant-4x2", "HalfCheetah-6x1"):
        for seed in (1, 2):
            write_run(results / "sens", "happo", task, seed, 10)
            for lam in (0.0, 0.2, 1.0):
                write_run(results / "sens", "madpo", task, seed, 10, overrides={"algo.lam": lam})
            for incentive in ("cs", "kl"):
                write_run(results / "abl", "madpo", task, seed, 10, overrides={"algo.incentive": incentive})
            for order in ("specialization", "default"):
                write_run(results / "abl", "madpo", task, seed, 10, overrides={"algo.order": order})
    result = build_report(ReportOptions([], reps=50, results_dir=results, reports_dir=tmp_path / "reports"))
    assert result.directory.name == "abl+sens"
    assert {
        "fig6_lambda_final",
        "fig6_lambda_curves",
        "fig5_incentive_final",
        "fig5_incentive_curves",
    } <= set(result.contents)
    assert not any(stem.startswith(("fig6_sigma", "fig4")) for stem in result.contents)
    # Runs that override another setting (lam, incentive) are not part of the order study: it compares
    # exactly the two overridden orders, plus the HAPPO reference row.
    order = pd.read_csv(result.directory / "fig9_order.csv")
    assert order["update order"].tolist() == ["default", "specialization", "HAPPO (reference)"]
    alone = build_report(
        ReportOptions(["abl"], reps=20, results_dir=results, reports_dir=tmp_path / "reports")
    )
    # Every arm is a line of the main figures, labelled by the overrides that set it apart; with only
    # MADPO arms there is nothing for the probability of improvement to compare against.
    arms = ["MADPO incentive=cs", "MADPO incentive=kl", "MADPO order=default", "MADPO order=specialization"]
    assert alone.contents["fig2_task_curves"]["legend"] == arms
    assert sorted(pd.read_csv(alone.directory / "table_aggregates.csv")["algorithm"]) == arms
    assert "fig_improvement" not in alone.contents
    assert any("needs a main arm and a baseline" in w for w in alone.warnings)
    assert {"fig5_incentive_final", "fig5_incentive_curves", "fig9_order_final", "fig9_order_curves"} <= set(
        alone.contents
    )
    # every run is drawn: the per-task panels count all 16 (2 tasks x 2 seeds x 4 arms)
    coverage = pd.read_csv(alone.directory / "coverage_curves.csv")
    per_task = coverage[coverage["figure"] == "fig2_task_curves"]
    assert per_task.groupby(["panel", "line"])["runs"].max().sum() == 16
    # --main and --baselines pick the pairs: by label or by algorithm
    picked = build_report(
        ReportOptions(
            ["sens"],
            reps=20,
            results_dir=results,
            reports_dir=tmp_path / "picked",
            main=["MADPO λ=1", "MADPO λ=0"],
            baselines=["happo"],
        )
    )
    improvement = pd.read_csv(picked.directory / "table_improvement.csv")
    pairs = sorted(zip(improvement["A"], improvement["X"], strict=True))
    assert pairs == [("MADPO λ=0", "HAPPO"), ("MADPO λ=1", "HAPPO")]
    nothing = build_report(
        ReportOptions(["sens"], reps=20, results_dir=results, reports_dir=tmp_path / "n", main=["hatrpo"])
    )
    assert any("--main hatrpo matches no arm" in w for w in nothing.warnings)
    assert sorted(result.contents["fig6_lambda_final"]["legend"]) == ["HAPPO (IQM, 95% CI)", "MADPO"]
    assert result.contents["fig5_incentive_curves"]["legend"] == ["MADPO incentive=cs", "MADPO incentive=kl"]
    lam = pd.read_csv(result.directory / "fig6_lambda.csv")
    assert lam["lambda"].tolist() == ["0", "0.2", "1", "HAPPO (reference)"]


def test_failed_build_keeps_the_earlier_report(main_report, tmp_path: Path) -> None:
    _, root = main_report
    reports = tmp_path / "reports"
    first = build_report(ReportOptions(["main"], reps=20, results_dir=root / "results", reports_dir=reports))
    marker = first.directory / "index.md"
    before = marker.read_text()
    with pytest.raises(ReportError, match="empty.json: cannot read reference scores"):
        build_report(
            ReportOptions(
                ["main"],
                reps=20,
                results_dir=root / "results",
                reports_dir=reports,
                reference_file=tmp_path / "empty.json",
            )
        )
    bad = tmp_path / "refs.json"
    bad.write_text(json.dumps({"version": 9, "scenarios": {}}))
    with pytest.raises(ReportError, match="no reference scores for scenario"):
        build_report(
            ReportOptions(
                ["main"], reps=20, results_dir=root / "results", reports_dir=reports, reference_file=bad
            )
        )
    assert marker.read_text() == before
    assert sorted(p.name for p in reports.iterdir()) == ["main"]  # no temporary directory left behind


def test_minmax_is_labelled(main_report, tmp_path: Path) -> None:
    _, root = main_report
    result = build_report(
        ReportOptions(
            ["main"], reps=20, normalize="minmax", results_dir=root / "results", reports_dir=tmp_path
        )
    )
    index = (result.directory / "index.md").read_text()
    assert index.count("min-max normalised return") >= 4  # header and every normalised caption
    assert "min-max" in (result.directory / "table_aggregates.md").read_text()


def test_cli_strict_missing_cells_and_bad_options(tmp_path: Path) -> None:
    results = tmp_path / "results"
    write_run(results / "s", "happo", "Ant-2x4", 1, 6)
    write_run(results / "s", "madpo", "Ant-2x4", 1, 6)
    pending = results / "s" / "pending"
    pending.mkdir()
    (pending / "state.json").write_text(
        json.dumps({"algo": "madpo", "env": "Ant-2x4", "seed": 2, "status": "pending"})
    )
    not_started = results / "s" / "not_started"  # an arm of the sweep with no run started yet
    not_started.mkdir()
    (not_started / "state.json").write_text(
        json.dumps({"algo": "mappo", "env": "Ant-2x4", "seed": 1, "status": "pending"})
    )
    runner = CliRunner()
    common = ["--results-dir", str(results), "--reports-dir", str(tmp_path / "reports"), "--reps", "20"]
    strict = runner.invoke(app, ["report", "s", "--strict", *common])
    assert strict.exit_code == 2
    assert "--strict: 2 cells have no complete result, e.g. s/not_started (mappo, Ant-2x4, seed 1)" in (
        strict.output
    )
    assert not (tmp_path / "reports" / "s").exists()
    ok = runner.invoke(app, ["report", "s", "--export", "parquet", *common])
    assert ok.exit_code == 0, ok.output
    assert "2 cells missing or unfinished" in ok.output
    index = (tmp_path / "reports/s/index.md").read_text()
    assert "s/pending (madpo, Ant-2x4, seed 2): status pending, no log" in index
    # pending cells are counted as what they are: no returns yet
    assert "- Runs: 4 in 3 cells (algorithm x task x overrides), 2 with returns;" in index
    assert "MADPO on Ant-2x4: 1 runs with returns (of 2 in the sweep), fewer than 5" in index
    assert "MAPPO on Ant-2x4: no run has returns yet (of 1 in the sweep)" in index
    assert "HAPPO on Ant-2x4: 1 runs with returns, fewer than 5" in index
    assert len(pd.read_parquet(tmp_path / "reports/s/tidy.parquet")) > 0
    for args, message in (
        (["--normalize", "zscore"], "--normalize 'zscore': must be one of reference, minmax"),
        (["--export", "xlsx"], "--export 'xlsx': must be one of csv, parquet"),
        (["--reps", "0"], "--reps 0: must be a positive integer"),
        (["--metric", "test"], "--metric 'test': must be one of eval, train"),
        (["--name", "../x"], "--name '../x': must be a plain directory name"),
        (["--name", "x\n"], "--name 'x\\n': must be a plain directory name"),  # matched whole
    ):
        bad = runner.invoke(app, ["report", "s", *common, *args])
        assert bad.exit_code == 2 and message in bad.output, bad.output
    unknown = runner.invoke(app, ["report", "nope", *common])
    assert unknown.exit_code == 2 and "sweep 'nope' not found" in unknown.output


def test_evaluation_returns_by_default_training_returns_on_request(tmp_path: Path) -> None:
    results = tmp_path / "results"
    for algo in ("madpo", "happo"):
        write_run(results / "s", algo, "Ant-2x4", 1, 12)
    shown = {}
    for metric in ("eval", "train"):
        result = build_report(
            ReportOptions(
                ["s"], reps=20, metric=metric, name=metric, results_dir=results, reports_dir=tmp_path
            )
        )
        shown[metric] = (result.directory / "index.md").read_text()
        table = (result.directory / "table_final_returns.md").read_text()
        shown[metric + "/table"] = table
    assert "`--metric eval`" in shown["eval"] and "Training episode return" not in shown["eval"]
    assert shown["eval"].count("Deterministic evaluation return") >= 2  # the header and the Fig. 2 caption
    assert "its last evaluation's mean return" in shown["eval"]
    assert "`--metric train`" in shown["train"] and "Deterministic evaluation" not in shown["train"]
    assert "mean training return over the last 10%" in shown["train"]
    assert shown["eval/table"] != shown["train/table"]  # other scores


def test_runs_without_evaluations_are_a_clear_error_that_names_the_train_metric(tmp_path: Path) -> None:
    results = tmp_path / "results"
    write_run(results / "old", "happo", "Ant-2x4", 1, 6, eval_interval=0)
    options = ReportOptions(["old"], reps=20, results_dir=results, reports_dir=tmp_path)
    with pytest.raises(ReportError, match=r"no evaluation returns in sweeps old .*--metric train"):
        build_report(options)


def test_dexhands_ports_get_their_own_fig4_panel(tmp_path: Path) -> None:
    results = tmp_path / "results"
    for algo in ("madpo", "happo"):
        write_run(results / "dex", algo, "MuJoCo-ShadowHandOver", 1, 6)
        write_run(results / "dex", algo, "Ant-2x4", 1, 6)
    result = build_report(
        ReportOptions(["dex"], iqm=True, reps=20, results_dir=results, reports_dir=tmp_path)
    )
    # Ant's panel would be the all-MA-MuJoCo one again (the same one task): drawn once
    assert result.contents["fig4_iqm"]["panels"] == [
        "All MA-MuJoCo (1 task)",
        "Bi-DexHands MuJoCo ports (1 task)",
    ]


def test_figure_functions_show_what_they_are_given() -> None:
    import numpy as np

    est = stats.Estimate(np.array([0.2, 0.5]), np.array([0.1, 0.4]), np.array([0.3, 0.6]), 10)
    panel = figures.CurvePanel("Ant", np.array([0.0, 1.0]), {"HAPPO": est, "MADPO": est})
    described = figures.describe(figures.curve_figure([panel, panel], "return", "t"))
    assert described["panels"] == ["Ant", "Ant"] and described["legend"] == ["MADPO", "HAPPO"]


def test_a_diverging_arm_is_drawn_off_scale_instead_of_flattening_the_other_curves() -> None:
    def est(values: list[float]) -> stats.Estimate:
        point = np.array(values)
        return stats.Estimate(point, point - 50.0, point + 50.0, 10)

    steps = np.array([0.0, 1.0, 2.0])
    lines = {"HAPPO": est([0.0, 900.0, 2000.0]), "MADPO": est([0.0, 1200.0, 2500.0])}
    fig = figures.curve_figure(
        [figures.CurvePanel("Cheetah", steps, {**lines, "released": est([0.0, -3e5, -7.5e6])})], "r", "t"
    )
    low, high = fig.axes[0].get_ylim()
    assert -500.0 < low < -50.0 and 2550.0 < high < 3000.0  # the two learning arms fill the panel
    notes = [t.get_text() for t in fig.axes[0].texts]
    assert notes == ["off scale: released -7.5e+06"]
    # arms of one scale keep matplotlib's own limits and get no note
    fig = figures.curve_figure([figures.CurvePanel("Cheetah", steps, lines)], "r", "t")
    assert len(fig.axes[0].texts) == 0 and fig.axes[0].get_ylim()[0] < -50.0
    # a line far above the rest is off scale too; when most lines would be, none is
    limits, off = figures.off_scale_lines({**lines, "runaway": est([0.0, 1e6, 1e7])})
    assert off == {"runaway": 1e7 + 50.0} and limits is not None and limits[1] < 3000.0
    assert figures.off_scale_lines({"a": est([0.0, 1.0, 2.0]), "b": est([1e7, 1e7, 1e7])}) == (None, {})


def test_reference_curves_from_another_code_base_are_drawn_and_scored_beside_the_runs(tmp_path: Path) -> None:
    results = tmp_path / "results"
    for seed in (1, 2):
        write_run(results / "val", "happo", "HalfCheetah-6x1", seed, 10)
    end = 10 * STEPS_PER_ITERATION  # the runs' last step; the reference ends there too
    rows = [
        {
            "scenario": "HalfCheetah-6x1",
            "seed": seed,
            "env_steps": step,
            "train_return": 10.0 * k,
            "eval_return": float("nan") if k % 2 else 100.0 * seed + k,
        }
        for seed in (1, 2, 3)
        for k, step in enumerate(range(0, end + 1, end // 10))
    ]
    reference = tmp_path / "harl.csv"
    pd.DataFrame(rows).to_csv(reference, index=False)
    options = ReportOptions(
        ["val"],
        reps=50,
        results_dir=results,
        reports_dir=tmp_path / "reports",
        references=[("HARL HAPPO", reference)],
    )
    result = build_report(options)
    assert result.contents["fig2_task_curves"]["legend"] == ["HAPPO", "HARL HAPPO"]
    # a reference is labelled as given (algorithms as the paper writes them)
    assert (label_of("DexterousHands HAPPO"), label_of("madpo_released")) == (
        "DexterousHands HAPPO",
        "MADPO_RELEASED",
    )
    finals = pd.read_csv(result.directory / "table_final_returns.csv")
    # the reference's final score is its last evaluation (NaN rows skipped): 100 * seed + 10, for 3 seeds
    assert finals["HARL HAPPO_n"].item() == 3
    assert finals["HARL HAPPO"].item() == pytest.approx(np.mean([110.0, 210.0, 310.0]))

    # a reference that ran twice as long is scored where the sweep's runs end, and does not make them
    # look unfinished
    longer = tmp_path / "longer.csv"
    extra = [
        {**r, "env_steps": r["env_steps"] + end, "eval_return": 9999.0} for r in rows if r["env_steps"] > 0
    ]
    pd.DataFrame(rows + extra).to_csv(longer, index=False)
    options.references = [("HARL HAPPO", longer)]
    again = pd.read_csv(build_report(options).directory / "table_final_returns.csv")
    assert again["HARL HAPPO"].item() == pytest.approx(finals["HARL HAPPO"].item())
    assert again["HAPPO_n"].item() == 2
    # a slice holds the reference to its seeds too, and is named apart from the whole sweep's report
    options.only = ["seed=1"]
    sliced = build_report(options)
    assert sliced.directory.name == "val.only-seed-1" and (tmp_path / "reports" / "val").is_dir()
    cut = pd.read_csv(sliced.directory / "table_final_returns.csv")
    assert (cut["HAPPO_n"].item(), cut["HARL HAPPO_n"].item()) == (1, 1)
    assert cut["HARL HAPPO"].item() == pytest.approx(110.0)
    assert (
        "- Slice: `--only seed=1`: the sweeps' other cells are left out"
        in (sliced.directory / "index.md").read_text()
    )
    with pytest.raises(ReportError, match="--reference 'happo': the sweeps have an algorithm of that name"):
        build_report(
            ReportOptions(
                ["val"],
                reps=20,
                results_dir=results,
                reports_dir=tmp_path / "r3",
                references=[("happo", reference)],
            )
        )

    bad = tmp_path / "bad.csv"
    bad.write_text("scenario,seed,steps\nHalfCheetah-6x1,1,0\n")
    with pytest.raises(ReportError, match=r"bad.csv: no column env_steps, train_return, eval_return"):
        build_report(
            ReportOptions(
                ["val"], reps=20, results_dir=results, reports_dir=tmp_path / "r2", references=[("X", bad)]
            )
        )
    cli = CliRunner().invoke(app, ["report", "val", "--results-dir", str(results), "--reference", "nolabel"])
    assert cli.exit_code == 2 and "--reference 'nolabel': give LABEL=FILE.csv" in cli.output


def test_marl_eval_export_is_what_marl_evals_own_loader_reads(tmp_path: Path) -> None:
    results = tmp_path / "results"
    for task in ("HalfCheetah-6x1", "Ant-4x2"):
        for seed in (1, 2):
            write_run(results / "me", "happo", task, seed, 10)
            write_run(results / "me", "madpo", task, seed, 10, overrides={"algo.sigma": 30.0})
    options = ReportOptions(
        ["me"], reps=20, export="marl-eval", results_dir=results, reports_dir=tmp_path / "r"
    )
    result = build_report(options)
    data = json.loads((result.directory / "marl_eval.json").read_text())
    # the documented schema: environment -> task -> algorithm -> run -> step_k / absolute_metrics
    assert list(data) == ["mamujoco"] and sorted(data["mamujoco"]) == ["Ant-4x2", "HalfCheetah-6x1"]
    cheetah = data["mamujoco"]["HalfCheetah-6x1"]
    assert sorted(cheetah) == ["happo", "madpo σ=30"] and sorted(cheetah["happo"]) == ["run_1", "run_2"]
    # the same steps for every arm and run of a task, as marl-eval looks them up
    grids = {
        tuple(r[k]["step_count"] for k in r if k.startswith("step_"))
        for a in cheetah.values()
        for r in a.values()
    }
    assert len(grids) == 1
    run = cheetah["happo"]["run_1"]
    steps = [k for k in run if k.startswith("step_")]
    assert steps == [f"step_{i}" for i in range(len(steps))] and len(steps) >= 2
    counts = [run[k]["step_count"] for k in steps]
    assert counts == sorted(counts) and all(isinstance(c, int) for c in counts)
    assert all(len(run[k]["return"]) == 1 for k in steps)
    assert run["absolute_metrics"]["return"] == run[steps[-1]]["return"]
    # and marl-eval's own pipeline reads it (installed --no-deps by .ci/run; its pins clash with ours)
    processing = pytest.importorskip("marl_eval.utils.data_processing_utils")
    processed = processing.data_process_pipeline(raw_data=data, metrics_to_normalize=["return"])
    final, curves = processing.create_matrices_for_rliable(processed, "mamujoco", ["return"])
    final, curves = (
        final["mean_norm_return"],
        curves["mean_norm_return"],
    )  # marl-eval's names after its pipeline
    assert final["happo"].shape == (2, 2) and final["madpo σ=30"].shape == (2, 2)  # runs x tasks
    assert curves["happo"].shape == (2, 2, len(steps))  # runs x tasks x logged steps
    assert ((final["happo"] >= 0) & (final["happo"] <= 1)).all()  # min/max normalised
    # an unbalanced grid (one arm with a run more) is refused in one line, not written to fail in marl-eval
    write_run(results / "me", "happo", "Ant-4x2", 3, 10)
    with pytest.raises(ReportError, match=r"same number of finished runs .*happo on Ant-4x2: 3"):
        build_report(options)


def test_an_arm_on_fewer_tasks_is_left_out_of_the_aggregates_instead_of_shrinking_them(
    tmp_path: Path,
) -> None:
    results = tmp_path / "results"
    for task in ("HalfCheetah-6x1", "Ant-4x2", "Walker2d-6x1"):
        for seed in (1, 2):
            write_run(results / "main", "happo", task, seed, 10)
            write_run(results / "main", "madpo", task, seed, 10)
    for seed in (1, 2):  # a sigma study beside it, on one task only
        write_run(results / "sig", "madpo", "Ant-4x2", seed, 10, overrides={"algo.sigma": 30.0})
    result = build_report(ReportOptions([], reps=20, results_dir=results, reports_dir=tmp_path / "r"))
    aggregates = pd.read_csv(result.directory / "table_aggregates.csv")
    assert sorted(aggregates["algorithm"]) == ["HAPPO", "MADPO"]
    assert (aggregates["runs"] == 6).all()  # over all three tasks
    assert any("left out of the final aggregates" in w and "MADPO σ=30" in w for w in result.warnings)
    # it is still a line of the per-task figure and a column of the per-task table
    assert "MADPO σ=30" in result.contents["fig2_task_curves"]["legend"]
    assert "MADPO σ=30" in pd.read_csv(result.directory / "table_final_returns.csv").columns
    # and the captions say so (they once claimed "the runs without overrides")
    assert "over each arm's finished runs" in (result.directory / "table_final_returns.md").read_text()
    assert "of every arm (an algorithm and the overrides" in (result.directory / "index.md").read_text()
    # an algorithm of its own on one task (the released preset on one robot) is left out the same way
    for seed in (1, 2):
        write_run(results / "main", "madpo_released", "HalfCheetah-6x1", seed, 10)
    again = build_report(ReportOptions([], reps=20, results_dir=results, reports_dir=tmp_path / "r2"))
    aggregates = pd.read_csv(again.directory / "table_aggregates.csv")
    assert sorted(aggregates["algorithm"]) == ["HAPPO", "MADPO"] and (aggregates["runs"] == 6).all()
    assert any("left out of the final aggregates" in w and "MADPO_RELEASED" in w for w in again.warnings)


def test_sweeps_that_differ_only_in_budget_are_kept_apart(tmp_path: Path) -> None:
    results = tmp_path / "results"
    for seed in (1, 2):
        # as two sweeps that override budget.total_steps (4e4 and 8e4 steps)
        write_run(
            results / "short", "happo", "HalfCheetah-6x1", seed, 10, overrides={"budget.total_steps": 40000}
        )
        write_run(
            results / "long", "happo", "HalfCheetah-6x1", seed, 20, overrides={"budget.total_steps": 80000}
        )
    result = build_report(ReportOptions([], reps=20, results_dir=results, reports_dir=tmp_path / "r"))
    assert result.contents["fig2_task_curves"]["legend"] == ["HAPPO (4e4 steps)", "HAPPO (8e4 steps)"]
    finals = pd.read_csv(result.directory / "table_final_returns.csv")
    # each is finished at its own budget: none is left out as stopped early
    assert finals["HAPPO (4e4 steps)_n"].item() == 2 and finals["HAPPO (8e4 steps)_n"].item() == 2
    assert not any("did not reach" in w for w in result.warnings)


def test_any_number_of_arms_gets_colours_and_algorithms_keep_theirs() -> None:
    from harness.report.figures import ALGORITHM_COLORS, colors_for

    labels = ["happo", "MADPO", *(f"MADPO σ={s}" for s in range(40))]  # e.g. a σ map with many arms
    colours = colors_for(labels)
    assert colours["happo"] == ALGORITHM_COLORS["happo"] and colours["MADPO"] == ALGORITHM_COLORS["madpo"]
    others = [colours[label] for label in labels[2:]]
    assert not set(others) & set(ALGORITHM_COLORS.values())
    assert len(set(others[:14])) == 14  # distinct until the palette runs out, then reused


def test_a_long_arm_label_is_cut_in_panel_notes_only() -> None:
    from harness.report.sections.estimates import NOTE_LABEL_WIDTH, _short

    long = "HAPPO train.actor_lr=0.0005, train.clip=0.1, train.hidden=[128, 128, 128]"
    assert len(_short(long)) == NOTE_LABEL_WIDTH and _short(long).endswith("…")
    assert _short("HAPPO") == "HAPPO"


def test_runs_table_and_warnings_name_arms_as_the_figures_do(tmp_path: Path) -> None:
    """An override every arm shares (the sweep's budget.total_steps) sets no arm apart, for MADPO as for
    HAPPO; the one that does is named by the arm label, not as JSON."""
    results = tmp_path / "results"
    budget = {"budget.total_steps": 10 * STEPS_PER_ITERATION}
    for seed in (1, 2):
        write_run(results / "map", "happo", "HalfCheetah-6x1", seed, 10, overrides=budget)
        for sigma in (30.0, 3.0):
            write_run(
                results / "map",
                "madpo",
                "HalfCheetah-6x1",
                seed,
                10,
                overrides={**budget, "algo.sigma": sigma},
            )
    result = build_report(ReportOptions([], reps=20, results_dir=results, reports_dir=tmp_path / "r"))
    runs = pd.read_csv(result.directory / "table_runs.csv", keep_default_na=False)
    assert runs[["algorithm", "overrides"]].values.tolist() == [
        ["HAPPO", "-"],
        ["MADPO", "σ=3"],
        ["MADPO", "σ=30"],
    ]
    warnings = "\n".join(result.warnings)
    assert "MADPO σ=30 on HalfCheetah-6x1: 2 runs with returns, fewer than 5" in warnings
    assert "HAPPO on HalfCheetah-6x1: 2 runs with returns, fewer than 5" in warnings
    assert not any("{" in w or "budget" in w for w in result.warnings)
    assert "- Runs: 6 in 3 cells" in (result.directory / "index.md").read_text()
