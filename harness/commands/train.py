"""`madpo train [OVERRIDES...]`: train one run into a run directory (config.yaml, run.mcap, checkpoint.pt)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import typer

from harness.console import console, fail, fail_unwritable


def default_run_dir(algo: str, env: str, seed: int) -> Path:
    return Path("results/train") / f"{algo}-{env}-s{seed}"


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
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(to_yaml(cfg))
    os.replace(tmp, path)


def train(
    overrides: list[str] = typer.Argument(  # noqa: B008 -- typer's declaration style
        None, help="Hydra overrides, e.g. algo=madpo env=HalfCheetah-6x1 seed=1 budget=smoke algo.lam=0.2"
    ),
    run_dir: Path | None = typer.Option(  # noqa: B008
        None,
        "--run-dir",
        help="Run directory (default results/train/<algo>-<env>-s<seed>); resumes if it holds one",
    ),
    tensorboard: bool = typer.Option(  # noqa: B008
        False, "--tensorboard", help="Also write TensorBoard events to RUN_DIR/tensorboard/ as the run goes"
    ),
) -> None:
    """Train one run; resumes from the run directory's checkpoint if there is one."""
    # The learning code (torch, MuJoCo, Hydra) loads here, not when the command line starts.
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from harness import runstate
    from harness import tensorboard as tb
    from harness.runlog import McapSink
    from madpo import metrics as M
    from madpo.config import ConfigError, compose_config
    from madpo.train import TrainingError, train_run

    try:
        cfg = compose_config(overrides or [])
    except ConfigError as exc:
        fail(str(exc))
    run_dir = run_dir or default_run_dir(cfg.algo.name, cfg.env.name, cfg.seed)
    try:
        _write_config(run_dir, cfg)
        sink = tb.with_tensorboard(
            McapSink(run_dir / runstate.LOG_FILE, flush_seconds=cfg.log.flush_seconds),
            run_dir,
            int(cfg.train.n_envs) * int(cfg.train.rollout_steps),
            live=tensorboard,
        )
    except OSError as exc:
        fail_unwritable(exc, run_dir, "--run-dir")
    columns = (
        TextColumn(f"{cfg.algo.name} {cfg.env.name} s{cfg.seed}"),
        BarColumn(bar_width=16),
        MofNCompleteColumn(),
        TextColumn("steps, return {task.fields[ret]}, {task.fields[sps]} steps/s, ETA"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console.get(), transient=False) as progress:
        task = progress.add_task("train", total=None, ret="-", sps="-")

        def on_progress(info: dict[str, Any]) -> None:
            ret = info[M.EPISODE_RETURN]  # None when no episode finished this iteration: keep the last
            progress.update(task, completed=info["env_steps"], total=info["total_steps"])
            progress.update(
                task, sps=f"{info[M.STEPS_PER_S]:.0f}", **({} if ret is None else {"ret": f"{ret:.1f}"})
            )

        try:
            summary = train_run(cfg, run_dir, sink, on_progress=on_progress)
        except TrainingError as exc:
            fail(str(exc))  # the sink was flushed; no footer, so the log reads as an unfinished run
    sink.close()
    final = summary["final_episode_return"]
    console.print(
        f"done: {summary['env_steps']} env steps, last episode return "
        f"{'-' if final is None else f'{final:.1f}'}, run dir {run_dir}"
        + ("" if summary["resumed_from"] is None else f" (resumed at iteration {summary['resumed_from']})"),
        highlight=False,
    )
