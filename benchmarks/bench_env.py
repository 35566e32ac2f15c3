"""Env steps per second: raw mj_step, gymnasium-robotics' parallel_env, and madpo's vector env, side by side.

For each scenario, in one run, interleaved in many short rounds so that machine load hits all alike:
  (a) raw: N MjData copies, `mj_step(model, data, nstep=frame_skip)` per copy with the same controls, and the
      same resets (mj_resetData, qpos/qvel, mj_forward) at the same steps as the vector env, so both simulate
      bit-identical trajectories (checked at the end);
  (b) mamujoco: gymnasium-robotics' MaMuJoCo parallel_env, one env, pre-generated random actions;
  (c) madpo's vector env with n_envs copies, in each observation mode.
Steps are counted per env copy; a rate is steps per round over the median round time, timed in CPU seconds of
the benchmark's thread (all of it is single-threaded), so that other processes on a shared machine do not
count as our time; wall-clock rates would drift with the machine's load.
Prints c/a and c/b and writes them to results/bench/env.json.

Usage: .venv/bin/python benchmarks/bench_env.py [--rounds 30] [--out results/bench/env.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import mujoco
import numpy as np

from madpo.envs import make_vec_env
from madpo.envs.catalog import MUJOCO_DEXHANDS_SCENARIOS, OBS_MODES
from madpo.envs.scenarios import reference_env

N_ENVS = 20
# Thread CPU time, not wall time: on a shared machine the wall clock also counts time spent descheduled.
clock = time.thread_time
# Vector-env steps and parallel_env steps per round, sized so each measurement of a round takes ~10-30 ms.
SCENARIOS: dict[str, tuple[int, int]] = {
    "HalfCheetah-6x1": (10, 100),
    "Ant-4x2": (4, 40),
    "Walker2d-6x1": (8, 80),
    "Humanoid-17x1": (4, 30),
}
GOAL = {"HalfCheetah-6x1": 0.75, "Ant-4x2": 0.75}  # goal: global mode >= 0.75 of raw mj_step
# The Bi-DexHands MuJoCo ports: vector-env steps per round. No parallel_env exists for them, so
# only raw physics (same ctrl, forearm forces and resets) is measured beside the vector env.
DEXHANDS = {name: 6 for name in MUJOCO_DEXHANDS_SCENARIOS}
DEXHANDS_GOAL = 0.7  # goal: each port in the mode it trains in (local), >= 0.7 of raw physics


class RawReplay:
    """N bare MjData copies that replay the vector env's controls and resets: the physics alone."""

    def __init__(self, venv):
        self.model, self.frame_skip = venv.model, venv.frame_skip
        self.datas = [mujoco.MjData(self.model) for _ in range(venv.n_envs)]
        for data, source in zip(self.datas, venv.datas, strict=True):
            self._reset_to(data, source.qpos.copy(), source.qvel.copy())

    def _reset_to(self, data, qpos: np.ndarray, qvel: np.ndarray) -> None:
        mujoco.mj_resetData(self.model, data)
        data.qpos[:] = qpos
        data.qvel[:] = qvel
        mujoco.mj_forward(self.model, data)

    def run(self, ctrls: np.ndarray, resets: list[list[tuple[int, np.ndarray, np.ndarray]]]) -> float:
        model, frame_skip, datas = self.model, self.frame_skip, self.datas
        start = clock()
        for ctrl, reset in zip(ctrls, resets, strict=True):
            for data, row in zip(datas, ctrl, strict=True):
                data.ctrl[:] = row
                mujoco.mj_step(model, data, frame_skip)
            for i, qpos, qvel in reset:
                self._reset_to(datas[i], qpos, qvel)
        return clock() - start


class DexHandsRawReplay(RawReplay):
    """RawReplay for the Shadow Hand ports: also replays the forearm forces (xfrc_applied)."""

    def run(self, controls: list[tuple[np.ndarray, np.ndarray]], resets) -> float:
        model, frame_skip, datas = self.model, self.frame_skip, self.datas
        start = clock()
        for (ctrl, xfrc), reset in zip(controls, resets, strict=True):
            for data, ctrl_row, xfrc_row in zip(datas, ctrl, xfrc, strict=True):
                data.ctrl[:] = ctrl_row
                data.xfrc_applied[:] = xfrc_row
                mujoco.mj_step(model, data, frame_skip)
            for i, qpos, qvel in reset:
                self._reset_to(datas[i], qpos, qvel)
        return clock() - start


def bench_dexhands(name: str, vec_steps: int, rounds: int, rng: np.random.Generator) -> dict:
    venvs = {
        mode: make_vec_env(name, N_ENVS, obs_mode=mode, seed=0, max_episode_steps=75) for mode in OBS_MODES
    }
    for venv in venvs.values():
        venv.reset()
    recorder = venvs["local"]
    replay = DexHandsRawReplay(recorder)
    seconds: dict[str, list[float]] = {"raw": [], **{mode: [] for mode in OBS_MODES}}
    for round_index in range(rounds):
        # Small actions keep the free-floating hands (Catch*) inside their reset limits for a few steps.
        actions = [[rng.uniform(-0.2, 0.2, (N_ENVS, d)) for d in recorder.act_dims] for _ in range(vec_steps)]
        controls = [recorder.to_controls(step_actions) for step_actions in actions]
        resets = []
        start = clock()
        for step_actions in actions:
            step = recorder.step(step_actions)
            resets.append(
                [
                    (i, recorder.datas[i].qpos.copy(), recorder.datas[i].qvel.copy())
                    for i, _, _ in step.episodes
                ]
            )
        seconds["local"].append(clock() - start)
        others = ["global", "raw"] if round_index % 2 == 0 else ["raw", "global"]
        for which in others:
            if which == "raw":
                seconds["raw"].append(replay.run(controls, resets))
            else:
                seconds[which].append(run_vec(venvs[which], actions, record=False)[0])
    same = all(
        np.array_equal(a.qpos, b.qpos) and np.array_equal(a.qvel, b.qvel)
        for a, b in zip(replay.datas, recorder.datas, strict=True)
    )
    rate = {k: vec_steps * N_ENVS / float(np.median(v)) for k, v in seconds.items()}
    return {
        "steps_per_s": {k: round(v, 1) for k, v in rate.items()},
        # The share of the vector env's time that is raw physics (mj_step with the same inputs).
        "ratio_vs_raw": {mode: round(rate[mode] / rate["raw"], 3) for mode in OBS_MODES},
        "raw_replay_identical": same,
        "env_steps_measured": {"vec": vec_steps * N_ENVS * rounds},
    }


def run_vec(venv, actions: list[list[np.ndarray]], record: bool):
    """Step `venv` through `actions`; with `record`, also return the controls and resets a replay needs."""
    if not record:
        start = clock()
        for step_actions in actions:
            venv.step(step_actions)
        return clock() - start, None, None
    ctrls = np.array([venv.to_ctrl(step_actions) for step_actions in actions])
    resets = []
    start = clock()
    for step_actions in actions:
        step = venv.step(step_actions)
        resets.append(
            [(i, venv.datas[i].qpos.copy(), venv.datas[i].qvel.copy()) for i, _, _ in step.episodes]
        )
    return clock() - start, ctrls, resets


def run_mamujoco(env, actions: list[dict[str, np.ndarray]]) -> float:
    start = clock()
    for step_actions in actions:
        _, _, terminated, truncated, _ = env.step(step_actions)
        if any(terminated.values()) or any(truncated.values()):
            env.reset()
    return clock() - start


def bench_scenario(name: str, vec_steps: int, ref_steps: int, rounds: int, rng: np.random.Generator) -> dict:
    venvs = {mode: make_vec_env(name, N_ENVS, obs_mode=mode, seed=0) for mode in OBS_MODES}
    for venv in venvs.values():
        venv.reset()
    recorder = venvs["global"]
    replay = RawReplay(recorder)
    reference = reference_env(name)
    reference.reset(seed=0)
    agents = reference.possible_agents
    low = [reference.action_space(a).low for a in agents]
    high = [reference.action_space(a).high for a in agents]

    seconds: dict[str, list[float]] = {"raw": [], "mamujoco": [], **{mode: [] for mode in OBS_MODES}}
    for round_index in range(rounds):
        actions = [
            [
                rng.uniform(lo, hi, (N_ENVS, len(lo))).astype(np.float32)
                for lo, hi in zip(low, high, strict=True)
            ]
            for _ in range(vec_steps)
        ]
        ref_actions = [
            {a: rng.uniform(lo, hi).astype(np.float32) for a, lo, hi in zip(agents, low, high, strict=True)}
            for _ in range(ref_steps)
        ]
        elapsed, ctrls, resets = run_vec(recorder, actions, record=True)
        seconds["global"].append(elapsed)
        others = [mode for mode in OBS_MODES if mode != "global"] + ["raw"]
        # The global run must come first (it records what the raw replay steps); the rest swap order.
        for which in others if round_index % 2 == 0 else reversed(others):
            if which == "raw":
                seconds["raw"].append(replay.run(ctrls, resets))
            else:
                seconds[which].append(run_vec(venvs[which], actions, record=False)[0])
        seconds["mamujoco"].append(run_mamujoco(reference, ref_actions))

    same = all(
        np.array_equal(a.qpos, b.qpos) and np.array_equal(a.qvel, b.qvel)
        for a, b in zip(replay.datas, recorder.datas, strict=True)
    )
    median = {k: float(np.median(v)) for k, v in seconds.items()}
    rate = {
        "raw": vec_steps * N_ENVS / median["raw"],
        "mamujoco": ref_steps / median["mamujoco"],
        **{mode: vec_steps * N_ENVS / median[mode] for mode in OBS_MODES},
    }
    reference.close()
    result = {
        "steps_per_s": {k: round(v, 1) for k, v in rate.items()},
        "ratio_vs_raw": {mode: round(rate[mode] / rate["raw"], 3) for mode in OBS_MODES},
        "ratio_vs_mamujoco": {mode: round(rate[mode] / rate["mamujoco"], 3) for mode in OBS_MODES},
        "raw_replay_identical": same,
        "env_steps_measured": {"vec": vec_steps * N_ENVS * rounds, "mamujoco": ref_steps * rounds},
    }
    if name in GOAL:
        result["goal_global_vs_raw"] = GOAL[name]
        result["meets_goal"] = bool(result["ratio_vs_raw"]["global"] >= GOAL[name])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=30, help="interleaved measurement rounds per scenario")
    parser.add_argument("--out", type=Path, default=Path("results/bench/env.json"))
    args = parser.parse_args()
    if args.rounds < 1:
        parser.error("--rounds must be >= 1")

    rng = np.random.default_rng(0)
    started = time.time()
    results = {}
    print(
        f"env steps per CPU second, n_envs={N_ENVS}, per env copy; {args.rounds} interleaved rounds, median"
    )
    width = max(len(name) for name in [*SCENARIOS, *DEXHANDS])
    print(f"{'scenario':<{width}} {'raw':>8} {'mamujoco':>9} {'global':>8} {'local':>8}", end="")
    print("  c/a glob  c/a loc  c/b glob  c/b loc")
    for name, (vec_steps, ref_steps) in SCENARIOS.items():
        r = bench_scenario(name, vec_steps, ref_steps, args.rounds, rng)
        results[name] = r
        s, a, b = r["steps_per_s"], r["ratio_vs_raw"], r["ratio_vs_mamujoco"]
        goal = (
            f"  (goal >= {r['goal_global_vs_raw']}: {'met' if r['meets_goal'] else 'NOT met'})"
            if name in GOAL
            else ""
        )
        print(
            f"{name:<{width}} {s['raw']:>8.0f} {s['mamujoco']:>9.0f} {s['global']:>8.0f} {s['local']:>8.0f}"
            f"  {a['global']:>8.2f} {a['local']:>8.2f} {b['global']:>9.2f} {b['local']:>8.2f}{goal}"
        )
        if not r["raw_replay_identical"]:
            print(f"  warning: {name}: the raw replay diverged from the vector env's trajectories")
    for name, vec_steps in DEXHANDS.items():
        r = bench_dexhands(name, vec_steps, args.rounds, rng)
        results[name] = r
        s, a = r["steps_per_s"], r["ratio_vs_raw"]
        r["goal_local_vs_raw"] = DEXHANDS_GOAL
        r["meets_goal"] = bool(a["local"] >= DEXHANDS_GOAL)
        print(
            f"{name:<{width}} {s['raw']:>8.0f} {'-':>9} {s['global']:>8.0f} {s['local']:>8.0f}"
            f"  {a['global']:>8.2f} {a['local']:>8.2f} {'-':>9} {'-':>8}"
            f"  (goal local >= {DEXHANDS_GOAL}: {'met' if r['meets_goal'] else 'NOT met'})"
        )
        if not r["raw_replay_identical"]:
            print(f"  warning: {name}: the raw replay diverged from the vector env's trajectories")
    report = {
        "benchmark": "env",
        "n_envs": N_ENVS,
        "rounds": args.rounds,
        "clock": "thread CPU time, median over rounds",
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "mujoco": mujoco.__version__},
        "seconds": round(time.time() - started, 1),
        "scenarios": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    tmp.replace(args.out)
    print(f"wrote {args.out} ({report['seconds']} s)")


if __name__ == "__main__":
    main()
