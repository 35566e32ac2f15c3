"""What a sweep is doing, read from disk: counts, running cells' steps and steps/s, ETA.

The live view of `madpo sweep` and `madpo status <sweep>` (from any terminal, while the sweep runs
locally, on Slurm, or after it was killed) both render `read_snapshot(sweep_dir)`, so they agree.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rich.console import Console
    from rich.live import Live

from harness import runstate
from harness.console import Styled, fitted_table, styled
from harness.runstate import SWEEP_FILE, read_grid

# The order statuses are listed in; "interrupted" is a "running" cell that no process holds.
STATUS_ORDER = ("done", "running", "interrupted", "failed", "pending")
STATUS_STYLE = {
    "done": "green",
    "running": "cyan",
    "interrupted": "yellow",
    "failed": "red",
    "pending": "dim",
}
STALE_PROGRESS_SECONDS = 120.0  # a running cell's steps/s older than this is left out of the ETA


@dataclass
class CellRow:
    cell_id: str
    algo: str
    env: str
    seed: int
    status: str
    attempts: int
    env_steps: int
    total_steps: int
    steps_per_s: float | None
    progress_age: float | None  # seconds since the cell last reported progress
    error: str | None  # the last line of the error tail, for failed cells
    wall_time: float | None = None  # seconds in the training loop by its latest progress (this attempt)


@dataclass
class SweepSnapshot:
    name: str
    rows: list[CellRow]
    damaged: list[str] = field(default_factory=list)  # one line per unreadable state record

    def count(self, status: str) -> int:
        return sum(row.status == status for row in self.rows)

    @property
    def steps_per_s(self) -> float:
        """The sweep's throughput from its cells' own progress: each cell that reported lately counts
        its steps over its time in the loop (evaluations and checkpoints included, which the last
        iteration's steps/s leaves out), summed. A cell that resumed counted earlier steps too, so it
        counts at most its last iteration's rate."""
        return sum(cell_rate(row) for row in self.rows if _reporting(row))

    @property
    def steps_done(self) -> int:
        """Steps trained in every cell so far (a done cell all of its own)."""
        return sum(row.env_steps for row in self.rows)

    @property
    def remaining_steps(self) -> int:
        """Steps still to train in cells that will run (failed cells are only rerun when asked)."""
        return sum(
            max(row.total_steps - row.env_steps, 0)
            for row in self.rows
            if row.status in ("running", "interrupted", "pending")
        )

    def eta_seconds(self, rate: float | None = None) -> float | None:
        """Remaining steps over `rate` (default steps_per_s); None when there is no rate to go by."""
        if self.remaining_steps == 0:
            return 0.0
        rate = self.steps_per_s if rate is None else rate
        return self.remaining_steps / rate if rate > 0 else None


def _reporting(row: CellRow) -> bool:
    """A cell with fresh progress trains somewhere, whatever its lock says from here (another host)."""
    return (
        row.status in ("running", "interrupted")
        and row.progress_age is not None
        and row.progress_age < STALE_PROGRESS_SECONDS
    )


def cell_rate(row: CellRow) -> float:
    """A cell's steps/s from its own progress: its steps over its time in the loop, at most the last
    iteration's rate (a resumed cell's steps include the earlier attempts')."""
    rates = [r for r in (row.steps_per_s,) if r is not None]
    if row.wall_time and row.wall_time > 0 and row.env_steps > 0:
        rates.append(row.env_steps / row.wall_time)
    return min(rates) if rates else 0.0


class RateTracker:
    """The sweep's rate as its step counts grow: steps done over the last `window` seconds of snapshots.

    It counts what every cell actually trained between two looks, so start-up, evaluation, checkpoints
    and cells finishing between looks are all in it; until it has `min_seconds` of growth to go by, it
    says None (use the cells' own rates).
    """

    def __init__(self, window: float = 300.0, min_seconds: float = 20.0) -> None:
        self.window, self.min_seconds = window, min_seconds
        self.samples: list[tuple[float, int]] = []

    def add(self, when: float, steps_done: int) -> float | None:
        if self.samples and steps_done < self.samples[-1][1]:
            self.samples.clear()  # a cell reran from scratch (--rerun-failed): start over
        self.samples.append((when, steps_done))
        while len(self.samples) > 2 and when - self.samples[1][0] >= self.window:
            self.samples.pop(0)
        return self.rate

    @property
    def rate(self) -> float | None:
        (t0, s0), (t1, s1) = self.samples[0], self.samples[-1]
        if t1 - t0 < self.min_seconds or s1 == s0:
            return None
        return (s1 - s0) / (t1 - t0)


def read_snapshot(sweep_dir: Path) -> SweepSnapshot:
    """The state of each cell of the sweep's current grid (grid.json), or of every cell dir without one."""
    grid = read_grid(sweep_dir)
    dirs = [sweep_dir / cell_id for cell_id in grid] if grid is not None else runstate.cell_dirs(sweep_dir)
    rows: list[CellRow] = []
    damaged: list[str] = []
    now = time.time()
    for cell_dir in dirs:
        if not (cell_dir / runstate.STATE_FILE).exists():
            continue  # listed in grid.json, not yet created (a sweep is preparing its cells)
        try:
            state = runstate.read_state(cell_dir)
        except runstate.RunStateError as exc:
            damaged.append(str(exc))
            continue
        status = runstate.effective_status(state, runstate.is_locked(cell_dir))
        progress = runstate.read_progress(cell_dir) if status != "pending" else None
        progress = progress or {}
        total = _int(progress.get("total_steps")) or _int(state.get("total_steps")) or 0
        steps = total if status == "done" else (_int(progress.get("env_steps")) or 0)
        updated = progress.get("time")
        tail = state.get("error_tail") or ""
        rows.append(
            CellRow(
                cell_id=cell_dir.name,
                algo=str(state.get("algo", "?")),
                env=str(state.get("env", "?")),
                seed=_int(state.get("seed")) or 0,
                status=status,
                attempts=_int(state.get("attempts")) or 0,
                env_steps=steps,
                total_steps=total,
                steps_per_s=_float(progress.get("steps_per_s")),
                wall_time=_float(progress.get("wall_time")),
                progress_age=now - updated if isinstance(updated, (int, float)) else None,
                error=tail.strip().splitlines()[-1] if status == "failed" and tail.strip() else None,
            )
        )
    return SweepSnapshot(sweep_dir.name, rows, damaged)


def _int(value: Any) -> int | None:
    return int(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def _float(value: Any) -> float | None:
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def compact_count(n: int) -> str:
    """Step counts in at most 6 characters: 4,000 / 848k / 1M / 2.5M / 1.23G."""
    if n < 10_000:
        return f"{n:,}"
    if n < 1_000_000:
        return f"{n / 1e3:.0f}k" if n < 999_500 else "1M"
    if n < 999_500_000:
        return f"{n / 1e6:.3g}M"
    return f"{n / 1e9:.3g}G"


def format_duration(seconds: float | None) -> str:
    if seconds is None:
        return "unknown"
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours}h{minutes:02d}m"
    return f"{minutes}m{secs:02d}s" if minutes else f"{secs}s"


def summary_line(snapshot: SweepSnapshot, rate: float | None = None) -> str:
    """Counts by status, the rate (`rate`, e.g. a RateTracker's, else the cells' own) and the ETA."""
    counts = ", ".join(
        f"{snapshot.count(s)} {s}" for s in STATUS_ORDER if snapshot.count(s) or s != "interrupted"
    )
    rate = snapshot.steps_per_s if rate is None else rate
    return (
        f"sweep {snapshot.name}: {len(snapshot.rows)} cells: {counts}; "
        f"{rate:,.0f} steps/s; ETA {format_duration(snapshot.eta_seconds(rate))}"
    )


MAX_LISTED_FAILURES = 10  # failed cells named one per line in a sweep's closing summary


def sweep_outcome(snapshot: SweepSnapshot, elapsed: str, report: str) -> tuple[list[str], int]:
    """The closing lines of `madpo sweep` and its exit code: 0 only when every cell of the grid is done.

    Otherwise 1, with the cells not done counted by status (pending: never started; interrupted:
    stopped, resumable; running: held by another process; failed, with each one's reason; damaged
    state records) and what to do about each.
    """
    total = len(snapshot.rows) + len(snapshot.damaged)
    done = snapshot.count("done")
    failed = [row for row in snapshot.rows if row.status == "failed"]
    if done == total and total > 0:
        return [
            f"sweep {snapshot.name} finished in {elapsed}: {done} of {total} cells done, 0 failed; "
            f"report: {report}"
        ], 0
    counts = [
        (snapshot.count("pending"), "pending (never started)"),
        (snapshot.count("interrupted"), "interrupted (resumable)"),
        (snapshot.count("running"), "running in another process"),
        (len(failed), "failed"),
        (len(snapshot.damaged), "with a damaged state record"),
    ]
    described = ", ".join(f"{n} {what}" for n, what in counts if n)
    lines = [
        f"sweep {snapshot.name} ended in {elapsed} with {total - done} of {total} cells not done: "
        f"{described or 'no cells'}; {done} done; report: {report}"
    ]
    for row in failed[:MAX_LISTED_FAILURES]:
        lines.append(f"failed {row.cell_id}: {row.error or 'no error recorded'}")
    if len(failed) > MAX_LISTED_FAILURES:
        lines.append(f"... and {len(failed) - MAX_LISTED_FAILURES} more failed cells (madpo status --all)")
    lines.extend(f"damaged: {line}" for line in snapshot.damaged)
    if snapshot.count("pending") or snapshot.count("interrupted"):
        lines.append("pending and interrupted cells start or resume when the same command runs again")
    if failed:
        lines.append(
            f"{len(failed)} cells failed (errors in their state.json); "
            "run again with --rerun-failed to retry them"
        )
    return lines, 1


def render(
    snapshot: SweepSnapshot, show_all: bool = False, width: int = 80, rate: float | None = None
) -> list[str]:
    """The summary line, a table of running (or, with show_all, every) cell, and failed cells' errors.

    Lines with ANSI styles (click drops them off a terminal). The table fits `width` by leaving out tries,
    steps/s and % in that order; cell ids are never cut. Lines are never folded either, so they can be
    read by grep and copied whole.
    """
    parts = [styled(summary_line(snapshot, rate), "bold")]
    shown = [
        row
        for row in snapshot.rows
        if show_all or row.status in ("running", "interrupted") or (row.status == "failed")
    ]
    if shown:
        rows = []
        for row in sorted(shown, key=lambda r: (STATUS_ORDER.index(r.status), r.cell_id)):
            fraction = row.env_steps / row.total_steps if row.total_steps else 0.0
            rate = cell_rate(row) if row.status == "running" else None
            rows.append(
                [
                    row.cell_id,
                    Styled(row.status, STATUS_STYLE[row.status]),
                    f"{compact_count(row.env_steps)}/{compact_count(row.total_steps)}",
                    f"{100 * fraction:.0f}%",
                    f"{rate:,.0f}" if rate is not None else "-",
                    str(row.attempts),
                ]
            )
        header = ["cell", "status", "steps", "%", "steps/s", "tries"]
        parts += fitted_table(header, rows, width, optional=["tries", "steps/s", "%"], right=header[2:])
    for row in snapshot.rows:
        if row.error:
            parts.append(styled(f"failed {row.cell_id}: {row.error}", "red"))
    for line in snapshot.damaged:
        parts.append(styled(f"damaged: {line}", "red"))
    return parts


def live_renderable(lines: list[str]) -> Any:
    """`render`'s lines as one rich Text for a Live view, never folded (as when printed)."""
    from rich.text import Text

    text = Text.from_ansi("\n".join(lines))
    text.no_wrap = True
    text.overflow = "ignore"
    return text


class LiveView:
    """The live view while a sweep runs: a rich Live table on a terminal, else a line per change."""

    def __init__(self, sweep_dir: Path, console: Console, min_interval: float = 1.0) -> None:
        self.sweep_dir = sweep_dir
        self.console = console
        self.min_interval = min_interval
        self._live: Live | None = None
        self._last = 0.0
        self._statuses: dict[str, str] = {}
        self._last_line = 0.0
        self.rates = RateTracker()

    def __enter__(self) -> LiveView:
        if self.console.is_terminal:
            from rich.live import Live

            self._live = Live(console=self.console, refresh_per_second=2, transient=False)
            self._live.__enter__()
        self.tick(force=True)
        return self

    def __exit__(self, *exc: object) -> None:
        self.tick(force=True)
        if self._live is not None:
            self._live.__exit__(None, None, None)
            self._live = None

    def tick(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < self.min_interval:
            return
        self._last = now
        snapshot = read_snapshot(self.sweep_dir)
        rate = self.rates.add(now, snapshot.steps_done)  # None until the counts have grown a while
        if self._live is not None:
            self._live.update(live_renderable(render(snapshot, width=self.console.width, rate=rate)))
            return
        # Not a terminal (CI logs, pipes): print what changed, and the summary every 30 s.
        changed = False
        for row in snapshot.rows:
            if self._statuses.get(row.cell_id) != row.status:
                if row.cell_id in self._statuses or row.status != "pending":
                    self.console.print(
                        f"{row.cell_id}: {row.status}", markup=False, highlight=False, soft_wrap=True
                    )
                self._statuses[row.cell_id] = row.status
                changed = True
        if force or changed or now - self._last_line > 30:
            self._last_line = now
            self.console.print(summary_line(snapshot, rate), markup=False, highlight=False, soft_wrap=True)


@dataclass
class SweepListing:
    name: str
    path: Path
    cells: int
    counts: dict[str, int]
    updated: float | None  # newest state change, epoch seconds
    damaged: int = 0  # cells whose state record cannot be read (counted in `cells`)


def list_sweeps(results_dir: Path) -> list[SweepListing]:
    """Every sweep under results_dir (a directory with sweep.yaml or cell state records)."""
    if not results_dir.is_dir():
        return []
    listings = []
    for path in sorted(p for p in results_dir.iterdir() if p.is_dir()):
        if not (path / SWEEP_FILE).exists() and not runstate.cell_dirs(path):
            continue
        snapshot = read_snapshot(path)
        mtimes = [
            (path / row.cell_id / runstate.STATE_FILE).stat().st_mtime
            for row in snapshot.rows
            if (path / row.cell_id / runstate.STATE_FILE).exists()
        ]
        listings.append(
            SweepListing(
                name=path.name,
                path=path,
                cells=len(snapshot.rows) + len(snapshot.damaged),
                counts={s: snapshot.count(s) for s in STATUS_ORDER},
                updated=max(mtimes) if mtimes else None,
                damaged=len(snapshot.damaged),
            )
        )
    return listings
