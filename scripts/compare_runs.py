"""Compare two runs of one config iteration by iteration: are they bit-identical, and if not, do they agree?

    python scripts/compare_runs.py RUN_A RUN_B [--metric episode_return] [--every 5]

For a change meant only for speed: train the same config and seed with the old code
(PYTHONPATH=<old checkout> madpo train ... --run-dir A) and the new (--run-dir B), then compare. It prints
the first iteration at which any logged training metric differs (timings aside) and, there and at the next
common iteration, the largest difference of a numeric metric relative to run A (how far apart the runs are
when they part), the chosen metric of both runs side by side (its mean over windows of --every
iterations), and both runs' evaluation returns. Exit status 0 whichever way they fall; 2 when a run log
cannot be read or the runs have no iterations in common.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from harness.runlog import RunLogError, read_run
from madpo import metrics as M
from madpo.sink import TOPIC_EVAL, TOPIC_ITERATION

# what differs between two identical runs anyway: clocks and rates
TIMING = {M.WALL_TIME, M.CPU_TIME, M.STEPS_PER_S, M.ROLLOUT_TIME, M.UPDATE_TIME, M.EVAL_TIME}


def records(run_dir: Path) -> tuple[dict[int, dict[str, Any]], dict[int, dict[str, Any]]]:
    """The run's iteration and evaluation records by iteration, from one read of its log (a resumed run's
    repeated iteration: the last wins)."""
    log = read_run(run_dir / "run.mcap", topics=[TOPIC_ITERATION, TOPIC_EVAL])
    return tuple(
        {int(r[M.ITERATION]): r for r in log.records.get(topic, [])}
        for topic in (TOPIC_ITERATION, TOPIC_EVAL)
    )


def first_difference(
    a: dict[int, dict], b: dict[int, dict], ignore: tuple[str, ...] = ()
) -> tuple[int, str] | None:
    """(iteration, metric) of the first logged value, timings aside, that differs between the runs (logs
    hold no nan: the writer stores non-finite values as null, so plain equality is exact). Metrics whose
    names start with one of `ignore` are left out (telemetry that one of the codes logs differently)."""
    for iteration in sorted(set(a) & set(b)):
        keys = (set(a[iteration]) | set(b[iteration])) - TIMING
        for key in sorted(k for k in keys if not (ignore and k.startswith(ignore))):
            if a[iteration].get(key) != b[iteration].get(key):
                return iteration, key
    return None


def largest_relative_difference(a: dict[str, Any], b: dict[str, Any]) -> tuple[str, float] | None:
    """(metric, |b - a| / |a|) of the numeric metric, timings aside, whose values in two records differ
    most relative to a's (inf where a's is 0 and b's is not); None when no numeric metric is in both."""
    largest = None
    for key in sorted((set(a) & set(b)) - TIMING - {M.ITERATION}):
        x, y = a[key], b[key]
        if isinstance(x, bool) or not isinstance(x, int | float) or not isinstance(y, int | float):
            continue
        relative = abs(y - x) / abs(x) if x else (0.0 if y == x else float("inf"))
        if largest is None or relative > largest[1]:
            largest = (key, relative)
    return largest


def window_mean(runs: dict[int, dict], window: list[int], metric: str) -> float | None:
    values = [runs[i][metric] for i in window if isinstance(runs[i].get(metric), int | float)]
    return sum(values) / len(values) if values else None


def fmt(value: Any) -> str:
    return "-" if value is None else f"{value:.6g}" if isinstance(value, float) else str(value)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_a", type=Path)
    parser.add_argument("run_b", type=Path)
    parser.add_argument("--metric", default=M.EPISODE_RETURN, help="iteration metric to print side by side")
    parser.add_argument(
        "--every", type=int, default=5, help="iterations per window of the side-by-side table"
    )
    parser.add_argument(
        "--ignore",
        action="append",
        default=[],
        metavar="PREFIX",
        help="leave out metrics whose names start with PREFIX (repeatable), e.g. incentive/ for telemetry",
    )
    args = parser.parse_args()
    if args.every < 1:
        parser.error(f"--every must be >= 1, got {args.every}")
    try:
        (a, eval_a), (b, eval_b) = records(args.run_a), records(args.run_b)
    except RunLogError as error:
        print(f"compare_runs: {error}", file=sys.stderr)
        return 2
    common = sorted(set(a) & set(b))
    if not common:
        print(f"compare_runs: {args.run_a} and {args.run_b} have no iteration in common", file=sys.stderr)
        return 2
    print(f"{len(common)} common iterations ({len(a)} in A, {len(b)} in B)")
    difference = first_difference(a, b, tuple(args.ignore))
    if difference is None:
        left_out = f" and metrics starting {', '.join(args.ignore)}" if args.ignore else ""
        print(
            f"bit-identical: every logged value but the timings{left_out} is equal at every common iteration"
        )
    else:
        print(f"first difference: iteration {difference[0]}, {difference[1]}")
        for iteration in [i for i in common if i >= difference[0]][:2]:
            largest = largest_relative_difference(a[iteration], b[iteration])
            if largest is not None:
                print(f"  iteration {iteration}: largest relative difference {largest[1]:.1e} ({largest[0]})")
    # windows of --every iterations: the metric's mean over the window's iterations that logged it (an
    # iteration ends no episode when every episode is longer than the rollout, e.g. HalfCheetah's 1000)
    print(f"\n{'iterations':>10} {'env steps':>10} {args.metric + ' A':>22} {args.metric + ' B':>22}")
    for start in range(0, len(common), args.every):
        window = common[start : start + args.every]
        print(
            f"{window[0]:>4}-{window[-1]:<5} {fmt(a[window[-1]].get(M.ENV_STEPS)):>10} "
            f"{fmt(window_mean(a, window, args.metric)):>22} {fmt(window_mean(b, window, args.metric)):>22}"
        )
    shared_evals = sorted(set(eval_a) & set(eval_b))
    if shared_evals:
        print(f"\n{'iteration':>9} {'eval return A':>14} {'eval return B':>14}")
        for iteration in shared_evals:
            print(
                f"{iteration:>9} {fmt(eval_a[iteration].get(M.EVAL_RETURN)):>14} "
                f"{fmt(eval_b[iteration].get(M.EVAL_RETURN)):>14}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
