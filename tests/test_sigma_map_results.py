"""docs/results/sigma_map: the incentive table's final returns are the per-run final returns' (one final score
across the report), for every scenario and sigma."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results" / "sigma_map"
ROUNDING = 0.005  # final_returns.csv holds 2 decimals; the incentive table is computed from those


def _per_run() -> dict[tuple[str, str], list[float]]:
    """(scenario, arm as the incentive table labels it) -> the runs' final returns."""
    frame = pd.read_csv(RESULTS / "final_returns.csv")
    out: dict[tuple[str, str], list[float]] = {}
    for row in frame.itertuples():
        arm = "HAPPO" if row.arm == "happo" else f"MADPO sigma={row.sigma:g}"
        out.setdefault((row.scenario, arm), []).append(float(row.final_return))
    return out


def test_incentive_table_final_returns_are_the_median_of_the_per_run_ones() -> None:
    per_run = _per_run()
    table = pd.read_csv(RESULTS / "incentive_strength.csv")
    # every MADPO arm of final_returns.csv has its row, and no row lacks its runs
    madpo = {key for key in per_run if key[1] != "HAPPO"}
    assert set(zip(table["scenario"], table["arm"], strict=True)) == madpo
    for row in table.to_dict("records"):
        scenario, arm = row["scenario"], row["arm"]
        runs = per_run[scenario, arm]
        assert row["runs"] == len(runs) == 2, (scenario, arm)
        final, happo = row["final return (median)"], row["HAPPO final return (median)"]
        assert abs(final - np.median(runs)) <= ROUNDING, (scenario, arm, final, runs)
        assert abs(happo - np.median(per_run[scenario, "HAPPO"])) <= ROUNDING, (scenario, happo)


def test_the_readme_table_is_the_mean_of_the_per_run_final_returns() -> None:
    """The README's table gives the seeds' mean; for two seeds it is the incentive table's median."""
    per_run = _per_run()
    text = (RESULTS / "README.md").read_text()
    scenarios = ["HalfCheetah-6x1", "Walker2d-6x1", "Ant-4x2"]
    rows = [
        [c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line.startswith("| ")
    ]
    rows = [cells for cells in rows if cells[0] in scenarios]
    assert [cells[0] for cells in rows] == scenarios
    sigmas = ["0.3", "1", "3", "10", "30", "100", "300", "1000"]
    for scenario, *values in rows:
        for arm, cell in zip([f"MADPO sigma={s}" for s in sigmas] + ["HAPPO"], values, strict=True):
            mean = float(cell.split(" ")[0].replace("−", "-"))
            assert abs(mean - np.mean(per_run[scenario, arm])) <= 0.5 + ROUNDING, (scenario, arm, cell)
