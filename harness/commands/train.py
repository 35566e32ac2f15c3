"""`madpo train [OVERRIDES...]`: train one run into a run directory (config.yaml, run.mcap, checkpoint.pt).

`-m` runs the cross product of comma lists (`madpo train -m algo=happo,mappo seed=1,2`) as an ad-hoc sweep
(harness/multirun.py); `--cfg` prints the resolved config and trains nothing.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

from harness.completion import complete_override
from harness.console import console, fail, fail_unwritable
from harness.multirun import default_run_dir

__all__ = ["default_run_dir", "train"]

PLAIN_PROGRESS_SECONDS = 30.0  # off a terminal: a progress line at most this often (and the last one)
HYDRA_CFG_WORDS = ("job", "all")  # `--cfg job` as Hydra spells it: the word after --cfg is not an override


def _write_config(run_dir: Path, cfg: Any) -> None:
    """Write config.yaml, refusing to overwrite one that belongs to a different run."""
    from omegaconf import OmegaConf

    from harness import runstate
    from madpo.config import to_yaml, upgrade_config
    from madpo.train import run_identity

    path = run_dir / runstate.CONFIG_FILE
    if path.exists():
        try:
            existing = OmegaConf.load(path)
        except Exception:
            fail(f"{path}: cannot be parsed; move it away or use another --run-dir")
        if run_identity(upgrade_config(existing)) != run_identity(cfg):
            fail(f"{run_dir} holds a run with a different config (see {path}); use another --run-dir")
    run_dir.mkdir(parents=True, exist_ok=True)
    runstate.write_text_atomic(path, to_yaml(cfg))  # a unique temporary name: never through a link


_HELD_LOCKS: list[Any] = []  # the run directory locks `train` holds while it runs


def _releasing_locks(command: Callable[..., None]) -> Callable[..., None]:
    """Release the run directory's lock however the command ends (in-process callers reuse the dir)."""

    @functools.wraps(command)
    def run(*args: Any, **kwargs: Any) -> None:
        try:
            command(*args, **kwargs)
        finally:
            while _HELD_LOCKS:
                _HELD_LOCKS.pop().release()

    return run


def _lock_run_dir(run_dir: Path) -> None:
    """Hold the run directory's lock (the one a sweep's cell takes) until the command ends.

    A second writer exits 2 naming the holder; a run directory that is a symbolic link is refused.
    """
    from harness import runstate

    lock = runstate.CellLock(run_dir)
    try:
        runstate.refuse_linked_dir(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        got = lock.acquire()
    except runstate.RunStateError as exc:
        fail(str(exc))
    except OSError as exc:
        fail_unwritable(exc, run_dir, "--run-dir")
    if not got:
        fail(
            f"{run_dir}: another process is writing this run ({lock.holder()}); wait for it to end or "
            "use another --run-dir"
        )
    _HELD_LOCKS.append(lock)  # released when the command returns or exits (_releasing_locks)


@_releasing_locks
def train(
    overrides: list[str] = typer.Argument(  # noqa: B008 -- typer's declaration style
        None,
        help="Hydra overrides, e.g. algo=madpo env=HalfCheetah-6x1 seed=1 budget=smoke algo.lam=0.2",
        autocompletion=complete_override,
    ),
    run_dir: Path | None = typer.Option(  # noqa: B008
        None,
        "--run-dir",
        help="Run directory (default results/train/<algo>-<env>-s<seed>, then -<hash> of any other "
        "overrides); resumes if it holds one",
    ),
    tensorboard: bool = typer.Option(  # noqa: B008
        False, "--tensorboard", help="Also write TensorBoard events to RUN_DIR/tensorboard/ as the run goes"
    ),
    wandb: bool = typer.Option(  # noqa: B008
        False,
        "--wandb",
        help="Also log to Weights & Biases (offline, for `wandb sync`, when it cannot be reached)",
    ),
    multirun: bool = typer.Option(  # noqa: B008
        False,
        "-m",
        "--multirun",
        help="Sweep the cross product of comma lists (algo=happo,mappo seed=1,2) as a sweep named after "
        "the overrides, in results/<name>/; the same command again resumes it",
    ),
    workers: int | None = typer.Option(  # noqa: B008
        None, "--workers", min=1, help="With -m: local worker processes (default: the number of cores)"
    ),
    print_cfg: bool = typer.Option(  # noqa: B008
        False, "--cfg", help="Print the resolved config (YAML) and exit without training"
    ),
) -> None:
    """Train one run; resumes from the run directory's checkpoint if there is one."""
    from harness.multirun import sweep_lists

    overrides = list(overrides or [])
    if print_cfg:
        overrides = [o for o in overrides if o not in HYDRA_CFG_WORDS]
    if multirun:
        if run_dir is not None:
            fail("--run-dir: a -m sweep keeps its runs in results/<sweep name>/<cell>/; leave --run-dir out")
        _multirun(overrides, workers, tensorboard, wandb, print_cfg)
        return
    listed = sweep_lists(overrides)
    if listed:
        fail(
            f"{listed[0]}: a comma list is a sweep; use -m (madpo train -m {' '.join(overrides)}) "
            "or madpo sweep"
        )
    if workers is not None:
        fail("--workers: only with -m (a single run trains in this process)")
    # The learning code (torch, MuJoCo, Hydra) loads here, not when the command line starts.
    from harness import runstate
    from harness import tensorboard as tb
    from harness.csvlog import with_csv
    from harness.runlog import McapSink
    from harness.wandb_log import WandbUnavailable, with_wandb
    from madpo import metrics as M
    from madpo.config import ConfigError, compose_config, to_yaml
    from madpo.train import TrainingError, train_run

    try:
        cfg = compose_config(overrides)
    except ConfigError as exc:
        fail(str(exc))
    if print_cfg:
        typer.echo(to_yaml(cfg), nl=False)
        return
    run_dir = run_dir or default_run_dir(cfg.algo.name, cfg.env.name, cfg.seed, overrides)
    _lock_run_dir(run_dir)
    try:
        _write_config(run_dir, cfg)
        runstate.record_plugins(run_dir)
        sink = tb.with_tensorboard(
            with_csv(McapSink(run_dir / runstate.LOG_FILE, flush_seconds=cfg.log.flush_seconds), run_dir),
            run_dir,
            int(cfg.train.n_envs) * int(cfg.train.rollout_steps),
            live=tensorboard,
        )
        sink = with_wandb(sink, run_dir, live=wandb)
    except WandbUnavailable as exc:
        fail(str(exc))
    except OSError as exc:
        fail_unwritable(exc, run_dir, "--run-dir")
    label = f"{cfg.algo.name} {cfg.env.name} s{cfg.seed}"
    with _progress_display(label) as on_record:

        def on_progress(info: dict[str, Any]) -> None:
            on_record(info["env_steps"], info["total_steps"], info[M.EPISODE_RETURN], info[M.STEPS_PER_S])

        try:
            summary = train_run(cfg, run_dir, sink, on_progress=on_progress)
        except TrainingError as exc:
            fail(str(exc))  # the sink was flushed; no footer, so the log reads as an unfinished run
        except OSError as exc:  # a full disk: the checkpoint written last is kept, temporary files removed
            fail(
                f"{runstate.disk_error_line(exc, run_dir)}; training stopped; the last checkpoint in "
                f"{run_dir} is kept and the same command resumes from it"
            )
    sink.close()
    final = summary["final_episode_return"]
    console.print(
        f"done: {summary['env_steps']} env steps, last episode return "
        f"{'-' if final is None else f'{final:.1f}'}, run dir {run_dir}"
        + ("" if summary["resumed_from"] is None else f" (resumed at iteration {summary['resumed_from']})"),
        highlight=False,
        soft_wrap=True,
    )


class _progress_display:  # noqa: N801 -- used as a context manager, named as one
    """A rich progress bar on a terminal; off one (a log, a pipe) a plain line at most every
    PLAIN_PROGRESS_SECONDS and at the last iteration, whole lines only."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.ret = "-"
        self.progress: Any = None
        self.last_line: float | None = None
        self.first: tuple[int, float] | None = None

    def __enter__(self) -> Any:
        rich_console = console.get()
        if rich_console.is_terminal:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            columns = (
                TextColumn(self.label),
                BarColumn(bar_width=16),
                MofNCompleteColumn(),
                TextColumn("steps, return {task.fields[ret]}, {task.fields[sps]} steps/s, ETA"),
                TimeRemainingColumn(),
            )
            self.progress = Progress(*columns, console=rich_console, transient=False)
            self.progress.__enter__()
            self.task = self.progress.add_task("train", total=None, ret="-", sps="-")
        self.started = time.monotonic()
        return self.record

    def __exit__(self, *exc: object) -> None:
        if self.progress is not None:
            self.progress.__exit__(*exc)

    def record(self, steps: int, total: int, ret: float | None, steps_per_s: float) -> None:
        if ret is not None:  # None when no episode finished this iteration: keep the last
            self.ret = f"{ret:.1f}"
        if self.progress is not None:
            self.progress.update(
                self.task, completed=steps, total=total, ret=self.ret, sps=f"{steps_per_s:.0f}"
            )
            return
        now = time.monotonic()
        if self.first is None:
            self.first = (steps, now)  # a resumed run starts part-way: its rate counts from here
        if self.last_line is not None and now - self.last_line < PLAIN_PROGRESS_SECONDS and steps < total:
            return
        self.last_line = now
        done, since = steps - self.first[0], now - self.first[1]
        average = done / since if done > 0 and since > 0 else steps_per_s
        line = plain_progress_line(self.label, steps, total, self.ret, steps_per_s, average)
        console.print(line, markup=False, highlight=False, soft_wrap=True)


def plain_progress_line(
    label: str, steps: int, total: int, ret: str, steps_per_s: float, average: float | None
) -> str:
    """`happo HalfCheetah-6x1 s1: 4,000/20,000 steps (20%), return 12.3, 1,234 steps/s, ETA 1m05s`.

    steps/s is the last iteration's; the ETA goes by `average`, the run's rate over this process's
    iterations, evaluations and checkpoints included."""
    from harness.progress import format_duration

    eta = (total - steps) / average if average else None
    percent = f" ({100 * steps / total:.0f}%)" if total else ""
    return (
        f"{label}: {steps:,}/{total:,} steps{percent}, return {ret}, {steps_per_s:,.0f} steps/s, "
        f"ETA {format_duration(eta)}"
    )


def _multirun(
    overrides: list[str], workers: int | None, tensorboard: bool, wandb: bool, print_cfg: bool
) -> None:
    """`madpo train -m ...`: write the ad-hoc sweep's file and run it as `madpo sweep FILE` would."""
    from harness.commands.sweep import sweep_command
    from harness.multirun import MultirunError, sweep_text, write_sweep
    from madpo.config import ConfigError, compose_config

    try:
        base = compose_config([])
    except ConfigError as exc:
        fail(str(exc))
    defaults = {"algo": base.algo.name, "env": base.env.name, "seed": base.seed, "budget": base.budget.name}
    results_dir = Path("results")
    try:
        if print_cfg:  # the sweep file it would run; its cells' configs: madpo sweep FILE --dry-run
            typer.echo(sweep_text(overrides, defaults)[1], nl=False)
            return
        path = write_sweep(overrides, defaults, results_dir)
    except MultirunError as exc:
        fail(str(exc))
    except OSError as exc:
        fail_unwritable(exc, results_dir, "the working directory")
    sweep_command(path=path, workers=workers, results_dir=results_dir, tensorboard=tensorboard, wandb=wandb)
