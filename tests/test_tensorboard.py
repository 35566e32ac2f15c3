"""TensorBoard views of run logs: live beside run.mcap (`--tensorboard`), and `madpo export tensorboard`."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from fake_vec_env import make_fake_vec_env
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from typer.testing import CliRunner

import madpo.envs
from harness import tensorboard as tb
from harness.cli import app
from harness.runlog import McapSink, read_run
from madpo.sink import TOPIC_EPISODE, TOPIC_EVAL, TOPIC_ITERATION

TINY = ["train.n_envs=2", "train.rollout_steps=50", "train.hidden=[16,16]", "budget.total_steps=300"]


def scalars(log_dir: Path) -> dict[str, list[tuple[int, float]]]:
    acc = EventAccumulator(str(log_dir), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def write_log(path: Path, iterations: range, start: int = 0, offset: float = 0.0) -> None:
    with McapSink(path) as sink:
        sink.begin(start)
        for i in iterations:
            sink.write(TOPIC_EPISODE, {"iteration": i, "env_steps": 100 * i + 50, "return": i + offset})
            sink.write(TOPIC_ITERATION, {"iteration": i, "env_steps": 100 * (i + 1), "loss/policy": 0.5 * i})
            if i % 2 == 0:
                sink.write(TOPIC_EVAL, {"iteration": i, "env_steps": 100 * (i + 1), "mean_return": 10.0 * i})


def test_export_writes_every_numeric_field_at_its_env_steps(tmp_path: Path) -> None:
    run = tmp_path / "results" / "s" / "cell"
    run.mkdir(parents=True)
    write_log(run / "run.mcap", range(5))
    result = CliRunner().invoke(app, ["export", "tensorboard", str(tmp_path / "results")])
    assert result.exit_code == 0, result.output
    assert "wrote TensorBoard events for 1 of 1 runs" in " ".join(result.output.split())
    got = scalars(run / tb.EVENTS_DIR)
    assert got["eval/mean_return"] == [(100, 0.0), (300, 20.0), (500, 40.0)]
    assert got["iteration/loss/policy"] == [(100 * (i + 1), 0.5 * i) for i in range(5)]
    assert got["episode/return"] == [(100 * i + 50, float(i)) for i in range(5)]
    assert not any(tag.endswith(("/iteration", "/env_steps")) for tag in got)
    # exporting again replaces the events instead of doubling them
    CliRunner().invoke(app, ["export", "tensorboard", str(run)])
    assert len(list((run / tb.EVENTS_DIR).iterdir())) == 1
    assert scalars(run / tb.EVENTS_DIR)["eval/mean_return"] == got["eval/mean_return"]


def test_a_resumed_live_view_shows_the_resumed_attempt_only_past_its_start(tmp_path: Path) -> None:
    log_dir = tmp_path / "events"
    first = tb.TensorBoardSink(log_dir, steps_per_iteration=100)
    first.begin(0)
    for i in range(6):
        first.write(TOPIC_EPISODE, {"iteration": i, "env_steps": 100 * i + 30, "return": float(i)})
        first.write(TOPIC_ITERATION, {"iteration": i, "env_steps": 100 * (i + 1), "loss": float(i)})
    first.close()
    second = tb.TensorBoardSink(log_dir, steps_per_iteration=100)  # resumed from a checkpoint at iteration 3
    second.begin(3)
    for i in range(3, 8):
        # the resumed attempt's first episode ends at step 360: the interrupted attempt's episode at 330 of
        # the same iteration is hidden too, since the purge starts at the iteration's first step (301)
        second.write(TOPIC_EPISODE, {"iteration": i, "env_steps": 100 * i + 60, "return": 10.0 + i})
        second.write(TOPIC_ITERATION, {"iteration": i, "env_steps": 100 * (i + 1), "loss": 10.0 + i})
    second.close()
    got = scalars(log_dir)
    kept = [(100, 0.0), (200, 1.0), (300, 2.0)]
    assert got["iteration/loss"] == [*kept, *[(100 * (i + 1), 10.0 + i) for i in range(3, 8)]]
    kept = [(30, 0.0), (130, 1.0), (230, 2.0)]
    assert got["episode/return"] == [*kept, *[(100 * i + 60, 10.0 + i) for i in range(3, 8)]]


def test_train_with_tensorboard_writes_events_beside_the_log(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(madpo.envs, "make_vec_env", make_fake_vec_env, raising=False)
    environ = set(os.environ)
    run = tmp_path / "run"
    result = CliRunner().invoke(app, ["train", "algo=happo", *TINY, "--run-dir", str(run), "--tensorboard"])
    assert result.exit_code == 0, result.output
    # the switch is an argument, not an environment variable the process and its children would inherit
    assert not [name for name in set(os.environ) - environ if "TENSORBOARD" in name.upper()]
    plain = tmp_path / "plain"
    result = CliRunner().invoke(app, ["train", "algo=happo", *TINY, "--run-dir", str(plain)])
    assert result.exit_code == 0, result.output
    assert not (plain / tb.EVENTS_DIR).exists()
    log = read_run(run / "run.mcap")
    got = scalars(run / tb.EVENTS_DIR)
    iterations = log.records[TOPIC_ITERATION]
    assert [step for step, _ in got["iteration/loss/policy"]] == [r["env_steps"] for r in iterations]
    assert [value for _, value in got["iteration/loss/policy"]] == pytest.approx(
        [r["loss/policy"] for r in iterations], rel=1e-6
    )


def test_a_sweep_cell_with_live_tensorboard_writes_each_event_once_and_export_leaves_running_cells(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from test_runner import logged_iterations, setup_sweep
    from test_runner_fakes import fake_train

    from harness import runner, runstate

    class WithLoss:  # the fake trainer's records plus a scalar for TensorBoard to show
        def __init__(self, sink: object) -> None:
            self.sink = sink

        def __getattr__(self, name: str) -> object:
            return getattr(self.sink, name)

        def write(self, topic: str, record: dict) -> None:
            self.sink.write(topic, {**record, "loss": 0.5 * record["iteration"]})

    def train(cfg, run_dir, sink, on_progress=None):  # noqa: ANN001, ANN202 -- runner's TrainFn
        return fake_train(cfg, run_dir, WithLoss(sink), on_progress)

    _, plans = setup_sweep(tmp_path)
    cell_dir = plans[0].cell_dir
    assert runner.run_cell(cell_dir, train, tensorboard=True) == "done"
    iterations = logged_iterations(cell_dir)
    got = scalars(cell_dir / tb.EVENTS_DIR)["iteration/loss"]
    assert [value for _, value in got] == [0.5 * i for i in iterations]  # each once: one writer, not two
    assert len(list((cell_dir / tb.EVENTS_DIR).iterdir())) == 1

    assert runner.run_cell(plans[2].cell_dir, train) == "done"  # without the switch: no events
    assert not (plans[2].cell_dir / tb.EVENTS_DIR).exists()

    running = plans[1].cell_dir
    write_log(running / "run.mcap", range(3))
    with runstate.holding_lock(running):
        result = CliRunner().invoke(app, ["export", "tensorboard", str(running)])
    assert result.exit_code == 0, result.output
    assert "still running" in result.output and not (running / tb.EVENTS_DIR).exists()


@pytest.mark.parametrize("tensorboard", [True, False])
def test_the_sweep_switch_reaches_the_cells_a_local_worker_runs(tmp_path: Path, tensorboard: bool) -> None:
    """`madpo sweep --tensorboard`: the local executor hands the switch to its worker processes."""
    from test_runner import setup_sweep
    from test_runner_fakes import fake_train

    from harness import sweep as sweeps
    from harness.executors import ExecutorSettings, make_executor

    _, plans = setup_sweep(tmp_path)
    executor = make_executor("local", ExecutorSettings(workers=1), fake_train, tensorboard=tensorboard)
    assert set(sweeps.run_cells(plans[:1], executor).values()) == {"done"}
    assert (plans[0].cell_dir / tb.EVENTS_DIR).is_dir() == tensorboard
