"""bench-report: `madpo report --iqm` over 250 synthetic runs (5 algorithms x 10 scenarios x 5 seeds) of
500 points each, written as real MCAP logs into a temporary results dir; goal: at most 60 s on 2 cores.

Also times rliable's own `get_interval_estimates` against harness/report/stats.py on the same final
scores (four aggregates, 50 000 reps, one algorithm), side by side, and checks they agree.

    .venv/bin/python benchmarks/bench_report.py [--iterations 500] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from harness.report import stats
from madpo.envs.catalog import MAMUJOCO_SCENARIOS

ALGORITHMS = ("madpo", "happo", "hatrpo", "mappo", "a2po")
SEEDS = (1, 2, 3, 4, 5)
GOAL_S = 60.0
TESTS = Path(__file__).resolve().parent.parent / "tests"  # holds synthetic_sweeps.py, test scaffolding


def rliable_side_by_side(reps: int = stats.AGGREGATE_REPS) -> tuple[float, float, float]:
    """(rliable seconds, ours seconds, largest difference) for four aggregates on 5 runs x 10 tasks."""
    from rliable import library as rly
    from rliable import metrics as rm

    scores = np.random.default_rng(0).normal(0.5, 0.2, size=(5, 10))

    def four(x: np.ndarray) -> np.ndarray:
        return np.array(
            [
                rm.aggregate_median(x),
                rm.aggregate_iqm(x),
                rm.aggregate_mean(x),
                rm.aggregate_optimality_gap(x),
            ]
        )

    started = time.perf_counter()
    np.random.seed(0)
    point, interval = rly.get_interval_estimates({"a": scores}, four, reps=reps)
    theirs = time.perf_counter() - started
    started = time.perf_counter()
    est = stats.interval_estimate(scores, stats.aggregates, reps, seed=0)
    ours = time.perf_counter() - started
    diff = float(
        np.max(
            np.abs(
                np.concatenate(
                    [point["a"] - est.point, interval["a"][0] - est.low, interval["a"][1] - est.high]
                )
            )
        )
    )
    return theirs, ours, diff


def main() -> None:
    sys.path.insert(0, str(TESTS))
    from synthetic_sweeps import write_sweep

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=500, help="points per run")
    parser.add_argument("--keep", type=Path, default=None, help="keep the results and report here")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench-report-")) if args.keep is None else args.keep
    try:
        started = time.perf_counter()
        cells = write_sweep(root / "results", "bench", ALGORITHMS, MAMUJOCO_SCENARIOS, SEEDS, args.iterations)
        print(
            f"wrote {len(cells)} synthetic runs x {args.iterations} points as MCAP logs in "
            f"{time.perf_counter() - started:.1f} s (not counted)"
        )
        madpo = Path(sys.executable).with_name("madpo")
        load_before = os.getloadavg()[0]
        command = [
            str(madpo),
            "report",
            "bench",
            "--iqm",
            "--results-dir",
            str(root / "results"),
            "--reports-dir",
            str(root / "reports"),
        ]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        started = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True)
        seconds = time.perf_counter() - started
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        if done.returncode != 0:
            print(done.stdout + done.stderr)
            raise SystemExit(f"bench-report: madpo report failed with exit code {done.returncode}")
        print(done.stdout.strip())
        verdict = "OK" if seconds <= GOAL_S else "OVER GOAL"
        print(
            f"madpo report --iqm, {len(cells)} runs x {args.iterations} points: {seconds:.1f} s wall "
            f"(goal {GOAL_S:.0f} s; {seconds / GOAL_S:.2f} of the goal) {verdict}"
        )
        # Wall time depends on what else runs; CPU time (all processes of the report) does much less.
        print(
            f"  CPU time {cpu:.1f} s on {os.cpu_count()} cores; load average before/after: "
            f"{load_before:.1f} / {os.getloadavg()[0]:.1f}"
        )
        theirs, ours, diff = rliable_side_by_side()
        print(
            f"four aggregates, 50000 reps, 5 runs x 10 tasks: rliable {theirs:.2f} s, madpo {ours:.2f} s "
            f"({theirs / ours:.0f}x faster), largest difference {diff:.1e}"
        )
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
