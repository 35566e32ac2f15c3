"""Env steps/s of the full training loop (rollout + update) at the paper's settings, one core, all algorithms.

    make bench-train            (or: python benchmarks/bench_train.py --iterations 8)

The paper's settings: 20 envs x 200 steps per iteration, 5 PPO epochs, one minibatch. Every algorithm of
the registry runs on one scenario of each MA-MuJoCo robot (--scenarios) in this one process (the released
preset, the same on every robot, on the first only), with HAPPO under preset=plain beside it (the cost of
the HARL preset's observation standardisation and LayerNorms), pinned to one CPU with one torch
thread. Iterations of the algorithms are interleaved (round robin) so that load from other processes on
a shared machine hits them alike; the first iteration of each is a warm-up and is not counted. Wall and
CPU time per iteration are compared with HAPPO's; so is "pooled" time, the median rollout time over all
algorithms (the same code runs for each) plus the algorithm's own update time, the least noisy of the
three on a busy machine and the one the goal (MADPO <= 1.10x HAPPO) is checked on. Raw physics is
measured in the same process: after each iteration of HAPPO and of its preset variants, bare `mj_step` on
copies of the model replays that iteration's controls from the states it started at (resetting a copy
where the rollout's episode ended), and "HAPPO trainer / raw physics" is the trainer's env steps per CPU
second over raw physics' (goals: >= 0.5 on HalfCheetah-6x1 and Humanoid-17x1, >= 0.8 on Ant-4x2); HATRPO /
HAPPO pooled has the goal <= 2.0 on Walker2d-6x1 and Humanoid-17x1. Beside the trainer's ratio: the
matrix products of HAPPO's update timed alone at their shapes (MKL's), and the ceiling they leave the
ratio, which no implementation of the same update on the machine can pass; and the LayerNorm kernels of
the update and the rollout timed alone, with the preset's cost they would leave on their own. The HARL
preset's cost (goal <= 1.10) is read at equal physics, (preset iteration - its raw physics + plain's raw
physics) / plain iteration, since the two presets' policies drive different trajectories; the wall ratio
as measured is printed beside it. `--algorithms hatrpo,madpo` runs only
those beside HAPPO (and HAPPO under preset=plain). Results go to results/bench/train.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections import Counter
from pathlib import Path

import numpy as np
import torch
from bench_divergence import best_times
from bench_env import RawReplay

from madpo import metrics as M
from madpo.algos import registered
from madpo.config import compose_config
from madpo.evaluate import Evaluator
from madpo.train import build, run_iteration, versions

SCENARIOS = ("HalfCheetah-6x1", "Ant-4x2", "Walker2d-6x1", "Humanoid-17x1")
GOALS = {"madpo_over_happo_pooled": 1.10, "happo_halfcheetah_steps_per_s": 4000, "harl_preset_cost": 1.10}
HATRPO_OVER_HAPPO = {"Walker2d-6x1": 2.0, "Humanoid-17x1": 2.0}  # goals, pooled: HATRPO at most 2x HAPPO
TRAINER_OVER_RAW = {"HalfCheetah-6x1": 0.5, "Ant-4x2": 0.8, "Humanoid-17x1": 0.5}  # goal per robot
PLAIN = "happo/plain"  # HAPPO with preset=plain: no HARL defaults (raw obs, exp std, plain MLPs)
# --preset-parts: HAPPO (HARL preset) with one of the preset's settings back at plain's, to split its cost
PRESET_PARTS = {
    "LayerNorms": "train.layer_norm=false",
    "observation standardisation": "train.obs_standardize=false",
    "sigmoid std": "train.std=exp",
    "affine action map": "train.action_map=clip",
}


def pin_to_one_cpu() -> int | None:
    if not hasattr(os, "sched_setaffinity"):
        return None
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return cpu


def bench_scenario(
    scenario: str, variants: dict[str, list[str]], iterations: int
) -> dict[str, dict[str, float]]:
    runs = {}
    for name, overrides in variants.items():
        cfg = compose_config([*overrides, f"env={scenario}", "torch_threads=1"])
        venv, algo, collector = build(cfg)
        collector.set_current(*venv.reset())
        runs[name] = (
            cfg,
            venv,
            algo,
            collector,
            {"wall": [], "cpu": [], "rollout": [], "update": [], "raw": []},
        )
    evaluation = {}
    try:
        for iteration in range(iterations + 1):
            for name, (cfg, venv, algo, collector, times) in runs.items():
                # the states the iteration starts at; HAPPO's variants (preset, plain, parts) replay their own
                replay = RawReplay(venv) if name.startswith("happo") else None
                wall0, cpu0 = time.perf_counter(), time.process_time()
                diagnostics, _ = run_iteration(cfg, algo, collector, iteration)
                wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
                if replay is not None:
                    ctrls, resets = rollout_controls(venv, collector.buffer)
                    raw = replay.run(ctrls, resets)
                if iteration == 0:
                    continue  # warm-up
                times["wall"].append(wall)
                times["cpu"].append(cpu)
                times["rollout"].append(diagnostics[M.ROLLOUT_TIME])
                times["update"].append(diagnostics[M.UPDATE_TIME])
                if replay is not None:
                    times["raw"].append(raw)
        evaluation = time_evaluation(*runs["happo"][:3])
        floors = kernel_floors(runs["happo"][0], runs["happo"][2])
    finally:
        for _, venv, _, _, _ in runs.values():
            venv.close()
    out = {}
    for name, (cfg, _, _, _, times) in runs.items():
        batch = cfg.train.n_envs * cfg.train.rollout_steps
        wall, cpu = statistics.median(times["wall"]), statistics.median(times["cpu"])
        out[name] = {
            "iteration_wall_s": wall,
            "iteration_cpu_s": cpu,
            "rollout_wall_s": statistics.median(times["rollout"]),
            "update_wall_s": statistics.median(times["update"]),
            "steps_per_s_wall": batch / wall,
            "steps_per_s_cpu": batch / cpu,
        }
        if times["raw"]:
            out[name]["raw_physics_cpu_s"] = statistics.median(times["raw"])
    # The rollout runs the same code for every algorithm, so its time is pooled over all of them: the
    # "pooled" ratio compares (pooled rollout + own update), which load spikes on one rollout cannot skew.
    # preset=plain rolls out with other code (raw observations, no LayerNorm): not pooled with the rest
    pooled_rollout = statistics.median(
        t for name, (*_, times) in runs.items() if name != PLAIN for t in times["rollout"]
    )
    for row in out.values():
        row["wall_vs_happo"] = row["iteration_wall_s"] / out["happo"]["iteration_wall_s"]
        row["cpu_vs_happo"] = row["iteration_cpu_s"] / out["happo"]["iteration_cpu_s"]
        row["pooled_vs_happo"] = (pooled_rollout + row["update_wall_s"]) / (
            pooled_rollout + out["happo"]["update_wall_s"]
        )
    # the same env steps, so the ratio of rates is the ratio of CPU times
    raw = out["happo"]["raw_physics_cpu_s"]
    out["happo"]["trainer_over_raw"] = raw / out["happo"]["iteration_cpu_s"]
    # no implementation of this update can beat the matrix products it must compute
    out["happo"]["update_matmul_floor_s"] = floors["matmul"]
    out["happo"]["trainer_over_raw_ceiling"] = raw / (raw + floors["matmul"])
    for key in ("layer_norm", "composed_layer_norm", "rollout_layer_norm"):
        if key in floors:
            out["happo"][f"{key}_s"] = floors[key]
    # The preset's policies act differently from plain's (another std, another action map), so their
    # rollouts cost the physics differently; on plain's physics the preset's own work costs this much
    plain = out[PLAIN]
    for row in out.values():
        if "raw_physics_cpu_s" in row and row is not plain:
            row["cpu_vs_plain_equal_physics"] = (own_work(row) + plain["raw_physics_cpu_s"]) / plain[
                "iteration_cpu_s"
            ]
    if evaluation:
        # evaluation on vs off: an evaluation's time spread over the iterations between two of them
        per_iteration = evaluation["seconds"] / evaluation["interval"]
        out["happo"]["eval_s"] = evaluation["seconds"]
        out["happo"]["eval_cost"] = (out["happo"]["iteration_wall_s"] + per_iteration) / out["happo"][
            "iteration_wall_s"
        ]
    return out


def own_work(row: dict[str, float]) -> float:
    """CPU seconds of an iteration without its raw physics: the trainer's own work."""
    return row["iteration_cpu_s"] - row["raw_physics_cpu_s"]


def kernel_floors(cfg, algo, reps: int = 5) -> dict[str, float]:
    """Seconds that the matrix products of one HAPPO update, and the LayerNorms of one HAPPO iteration,
    take alone, each kernel timed here at its shape.

    Per gradient step of each agent's actor and of the critic (Linear layers of train.hidden): the
    forward product of every layer, the weight-gradient product of every layer, and the input-gradient
    product of every layer but the first; per agent also the closing forward pass on the whole batch.
    Each product is MKL's, in the layout autograd calls it with, the best of `reps` calls after a warm-up:
    "matmul" is a floor that no implementation of the same update on this machine gets under.

    With train.layer_norm, "layer_norm" counts PyTorch's LayerNorm kernels as the update runs them: the
    actors' input one once per agent and update (`GaussianActor.prepared`), the critic's forward and
    backward per step, every hidden one forward and backward per step and forward in the actors' closing
    pass. "rollout_layer_norm" counts the rollout's: the stacked actors' forward per environment step,
    and the critic's forward once over the rollout's states. Warm kernels in a loop run faster than
    between physics steps, so both are floors of what HARL's feature normalisation costs with the
    kernels this machine has. "composed_layer_norm" is the same update count with a LayerNorm built from
    PyTorch's elementwise and reduction ops (autograd's backward): the other way PyTorch offers to
    compute it.
    """
    spec, train = algo.spec, cfg.train
    batch = train.n_envs * train.rollout_steps
    products: Counter[tuple[str, int, int, int]] = Counter()
    norms: Counter[tuple[str, int, int]] = Counter()

    def count_net(
        sizes: list[int], n_nets: int, steps: int, minibatches: int, closing: bool, prepared: bool
    ) -> None:
        rows, updates = batch // minibatches, n_nets * steps * minibatches
        for k, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            products[("forward", rows, fan_in, fan_out)] += updates
            products[("weight", rows, fan_in, fan_out)] += updates
            if k:
                products[("input", rows, fan_in, fan_out)] += updates
            if closing:
                products[("forward", batch, fan_in, fan_out)] += n_nets
            if not train.layer_norm:
                continue
            if k == 0 and prepared:  # before the first layer, normalised once per update
                norms[("forward", batch, fan_in)] += n_nets
            elif k == 0:  # before the first layer, its weights' gradient every step
                norms[("step", rows, fan_in)] += updates
            else:  # after every hidden layer
                norms[("step_through", rows, fan_in)] += updates
                norms[("forward", batch, fan_in)] += n_nets if closing else 0

    hidden = list(train.hidden)
    count_net(
        [spec.obs_dim, *hidden, spec.act_dim],
        spec.n_agents,
        train.ppo_epochs,
        train.num_minibatches,
        closing=True,
        prepared=True,
    )
    count_net(
        [spec.state_dim, *hidden, 1],
        1,
        train.critic_epochs,
        train.critic_num_minibatches,
        closing=False,
        prepared=False,
    )
    floors = {"matmul": sum(count * time_matmul(*shape, reps) for shape, count in products.items())}
    if train.layer_norm:
        floors["layer_norm"] = sum(count * time_layer_norm(*shape, reps) for shape, count in norms.items())
        floors["composed_layer_norm"] = sum(
            count * time_layer_norm(*shape, reps, composed) for shape, count in norms.items()
        )
        per_step = sum(
            time_layer_norm_inference((spec.n_agents, train.n_envs, d), reps) for d in [spec.obs_dim, *hidden]
        )
        values = sum(
            time_layer_norm_inference((batch + train.n_envs, d), reps) for d in [spec.state_dim, *hidden]
        )
        floors["rollout_layer_norm"] = train.rollout_steps * per_step + values
    return floors


def best_seconds(fn, reps: int) -> float:
    """The fastest of `reps` calls of fn after a warm-up call."""
    fn()
    return best_times([fn], reps)[0]


def time_matmul(kind: str, rows: int, fan_in: int, fan_out: int, reps: int) -> float:
    """Best seconds of one Linear layer's product: forward x W^T + b, weight gradient g^T x, input
    gradient g W."""
    x, g = torch.randn(rows, fan_in), torch.randn(rows, fan_out)
    weight, bias = torch.randn(fan_out, fan_in), torch.randn(fan_out)
    products = {
        "forward": lambda: torch.addmm(bias, x, weight.t()),
        "weight": lambda: torch.mm(g.t(), x),
        "input": lambda: torch.mm(g, weight),
    }
    return best_seconds(products[kind], reps)


def time_layer_norm(kind: str, rows: int, dim: int, reps: int, norm=None) -> float:
    """Best seconds of one LayerNorm in an update: its forward alone (kind "forward"), forward and backward
    to its weights only ("step"), or also to its input ("step_through"). `norm` replaces PyTorch's kernel
    (it takes torch.nn.functional.layer_norm's arguments)."""
    norm = norm or torch.nn.functional.layer_norm
    x = torch.randn(rows, dim, requires_grad=kind == "step_through")
    weight, bias = torch.ones(dim, requires_grad=True), torch.zeros(dim, requires_grad=True)
    grad = torch.randn(rows, dim)

    def forward() -> None:
        with torch.no_grad():
            norm(x, (dim,), weight, bias)

    def step() -> None:
        norm(x, (dim,), weight, bias).backward(grad)

    return best_seconds(forward if kind == "forward" else step, reps)


def time_layer_norm_inference(shape: tuple[int, ...], reps: int) -> float:
    """Best seconds of one rollout LayerNorm (inference mode, the affine part in the kernel) at `shape`:
    the mean of 100 calls, so that the call's own overhead is counted as the rollout pays it."""
    x, weight, bias = torch.randn(shape), torch.ones(shape[-1]), torch.zeros(shape[-1])

    def hundred() -> None:
        with torch.inference_mode():
            for _ in range(100):
                torch.nn.functional.layer_norm(x, shape[-1:], weight, bias)

    return best_seconds(hundred, reps) / 100


def composed(
    x: torch.Tensor, shape: tuple[int, ...], weight: torch.Tensor, bias: torch.Tensor
) -> torch.Tensor:
    """LayerNorm from PyTorch's elementwise and reduction ops (eps 1e-5, as nn.LayerNorm's default)."""
    centred = x - x.mean(-1, keepdim=True)
    rstd = torch.rsqrt(centred.square().mean(-1, keepdim=True) + 1e-5)
    return torch.addcmul(bias, centred * rstd, weight)


def rollout_controls(venv, buffer) -> tuple[np.ndarray, list[list[tuple[int, np.ndarray, np.ndarray]]]]:
    """The controls [steps, n_envs, nu] the last rollout gave the physics, and where its episodes ended (a
    replay resets those copies to the model's initial state: the reset noise does not change the cost)."""
    ctrls, resets = [], []
    model = venv.model
    for t in range(buffer.steps):
        actions = [buffer.actions[a, t, :, :dim].numpy() for a, dim in enumerate(venv.act_dims)]
        ctrls.append(venv.to_ctrl(actions))
        ended = np.flatnonzero(buffer.terminated_np[t] | buffer.truncated_np[t])
        resets.append([(int(i), model.qpos0.copy(), np.zeros(model.nv)) for i in ended])
    return np.stack(ctrls), resets


def time_evaluation(cfg, venv, algo) -> dict[str, float]:
    """One evaluation at the paper budget's settings (HARL: 20 episodes on 10 copies, every 25
    iterations) with HAPPO's policies after the measured iterations."""
    paper = compose_config(["algo=happo", f"env={cfg.env.name}", "budget=paper", "torch_threads=1"])
    evaluator = Evaluator(paper)
    try:
        t0 = time.perf_counter()
        result = evaluator.evaluate(algo.actors, 0)
        seconds = time.perf_counter() - t0
    finally:
        evaluator.close()
    return {"seconds": seconds, "interval": paper.eval.interval, "steps": float(sum(result.lengths))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=8, help="measured iterations per algorithm")
    parser.add_argument("--out", type=Path, default=Path("results/bench/train.json"))
    parser.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma-separated scenarios")
    parser.add_argument(
        "--divergence-samples",
        default="256,1000",
        help="extra MADPO rows at these algo.divergence_samples values, comma-separated ('' for none)",
    )
    parser.add_argument(
        "--algorithms",
        default="",
        help="comma-separated registry names to run beside HAPPO (default: every algorithm)",
    )
    parser.add_argument(
        "--preset-parts",
        action="store_true",
        help="also HAPPO with each HARL-preset setting switched off alone: what each costs",
    )
    args = parser.parse_args()
    if args.iterations < 1:
        parser.error(f"--iterations must be >= 1, got {args.iterations}")
    try:
        extra = [int(n) for n in args.divergence_samples.split(",") if n.strip()]
    except ValueError:
        parser.error(
            f"--divergence-samples must be comma-separated integers, got {args.divergence_samples!r}"
        )
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    if not scenarios:
        parser.error("--scenarios is empty")
    chosen_algorithms = [a.strip() for a in args.algorithms.split(",") if a.strip()]
    unknown = sorted(set(chosen_algorithms) - set(registered()))
    if unknown:
        parser.error(f"--algorithms: unknown {', '.join(unknown)} (known: {', '.join(registered())})")
    cpu = pin_to_one_cpu()
    others = chosen_algorithms or list(registered())
    algorithms = ["happo", *[a for a in others if a != "happo"]]
    if "madpo" not in algorithms:
        extra = []  # the divergence-sample rows are MADPO's
    variants = {name: [f"algo={name}"] for name in algorithms}
    variants |= {f"madpo/n={n}": ["algo=madpo", f"algo.divergence_samples={n}"] for n in extra}
    variants[PLAIN] = ["algo=happo", "preset=plain"]
    if args.preset_parts:
        variants |= {f"happo/-{part}": ["algo=happo", override] for part, override in PRESET_PARTS.items()}
    print(
        f"bench-train: 20 envs x 200 steps, 5 PPO epochs, torch_threads=1, pinned to cpu {cpu}, "
        f"{args.iterations} measured iterations each (median), load average {os.getloadavg()[0]:.1f}"
    )
    results = {}
    for k, scenario in enumerate(scenarios):
        chosen = {n: o for n, o in variants.items() if k == 0 or n != "madpo_released"}
        results[scenario] = bench_scenario(scenario, chosen, args.iterations)
        print(f"\n{scenario}")
        w = max(12, *(len(name) for name in results[scenario]))
        print(
            f"  {'algo':<{w}} {'steps/s':>8} {'(cpu)':>8} {'rollout s':>10} {'update s':>9} "
            f"{'wall/HAPPO':>11} {'cpu/HAPPO':>10} {'pooled/HAPPO':>13}"
        )
        for name, row in results[scenario].items():
            print(
                f"  {name:<{w}} {row['steps_per_s_wall']:>8.0f} {row['steps_per_s_cpu']:>8.0f} "
                f"{row['rollout_wall_s']:>10.3f} {row['update_wall_s']:>9.3f} "
                f"{row['wall_vs_happo']:>10.2f}x {row['cpu_vs_happo']:>9.2f}x "
                f"{row['pooled_vs_happo']:>12.2f}x"
            )
        happo = results[scenario]["happo"]
        print(
            f"{scenario} HAPPO trainer / raw physics: {happo['trainer_over_raw']:.2f} "
            f"(raw mj_step {happo['raw_physics_cpu_s']:.3f} cpu s of HAPPO's {happo['iteration_cpu_s']:.3f} "
            "per iteration, the same controls)"
        )
        print(
            f"  HAPPO update's matrix products alone, timed at its shapes here: "
            f"{happo['update_matmul_floor_s']:.3f} s of its {happo['update_wall_s']:.3f} s; beside raw "
            f"physics the trainer / raw physics cannot exceed {happo['trainer_over_raw_ceiling']:.2f}"
        )
        if "eval_cost" in happo:
            print(
                f"  evaluation (20 episodes on 10 copies, every 25 iterations): {happo['eval_s']:.1f} s "
                f"each; {scenario} HAPPO with / without evaluation: {happo['eval_cost']:.2f}x"
            )
    checks = {}
    if "madpo" in algorithms:
        worst = max(results[s]["madpo"]["pooled_vs_happo"] for s in scenarios)
        checks["madpo_over_happo_pooled"] = {
            "value": worst,
            "goal": f"<= {GOALS['madpo_over_happo_pooled']}",
            "met": worst <= GOALS["madpo_over_happo_pooled"],
        }
    for scenario, goal in HATRPO_OVER_HAPPO.items():
        if "hatrpo" in algorithms and scenario in results:
            ratio = results[scenario]["hatrpo"]["pooled_vs_happo"]
            checks[f"hatrpo_over_happo_pooled_{scenario}"] = {
                "value": ratio,
                "goal": f"<= {goal}",
                "met": ratio <= goal,
            }
    if "HalfCheetah-6x1" in results:
        hc = results["HalfCheetah-6x1"]["happo"]["steps_per_s_wall"]
        checks["happo_halfcheetah_steps_per_s"] = {
            "value": hc,
            "goal": f">= {GOALS['happo_halfcheetah_steps_per_s']}",
            "met": hc >= GOALS["happo_halfcheetah_steps_per_s"],
        }
    for scenario, goal in TRAINER_OVER_RAW.items():
        if scenario in results:
            ratio = results[scenario]["happo"]["trainer_over_raw"]
            ceiling = results[scenario]["happo"]["trainer_over_raw_ceiling"]
            checks[f"happo_trainer_over_raw_{scenario}"] = {
                "value": ratio,
                "goal": f">= {goal}",
                "met": ratio >= goal,
                "ceiling": ceiling,
            }
    # HAPPO (HARL preset) over HAPPO (plain), whole iterations (the preset costs in the rollout too)
    cost = {s: 1.0 / results[s][PLAIN]["wall_vs_happo"] for s in scenarios}
    equal_physics = {s: results[s]["happo"]["cpu_vs_plain_equal_physics"] for s in scenarios}
    # plain's work plus the preset's LayerNorm kernels and nothing else: no implementation that computes
    # HARL's network with PyTorch's LayerNorm gets the preset's cost under this
    preset_floor = {
        s: 1.0
        + (results[s]["happo"]["layer_norm_s"] + results[s]["happo"]["rollout_layer_norm_s"])
        / results[s][PLAIN]["iteration_cpu_s"]
        for s in scenarios
    }
    for scenario, ratio in cost.items():
        rows = results[scenario]
        cpu_ratio = 1.0 / rows[PLAIN]["cpu_vs_happo"]
        print(
            f"{scenario} HAPPO HARL preset / plain: {ratio:.2f} wall, {cpu_ratio:.2f} cpu; at equal physics "
            f"{equal_physics[scenario]:.2f} (raw mj_step of each one's own controls: preset "
            f"{rows['happo']['raw_physics_cpu_s']:.3f} s, plain {rows[PLAIN]['raw_physics_cpu_s']:.3f} s)"
        )
        happo = rows["happo"]
        print(
            f"  {scenario} HARL preset's LayerNorms alone (PyTorch's kernels, timed at its shapes here): "
            f"update {happo['layer_norm_s']:.3f} s, rollout {happo['rollout_layer_norm_s']:.3f} s. With no "
            f"other cost the preset / plain would be {preset_floor[scenario]:.2f}. The update's LayerNorms "
            f"built from PyTorch's elementwise ops instead: {happo['composed_layer_norm_s']:.3f} s"
        )
        if args.preset_parts:
            # what switching one setting off saves of the HARL-preset iteration (CPU time), as measured and
            # counting the trainer's own work only (each variant's raw physics taken out)
            happo_cpu = rows["happo"]["iteration_cpu_s"]
            parts = ", ".join(
                f"{part} {1.0 - rows[f'happo/-{part}']['cpu_vs_happo']:+.0%} "
                f"({(own_work(rows['happo']) - own_work(rows[f'happo/-{part}'])) / happo_cpu:+.0%})"
                for part in PRESET_PARTS
            )
            print(
                f"  {scenario} HARL preset's parts (HAPPO iteration saved with each off alone; in brackets "
                f"at equal physics): {parts}"
            )
    # the goal counts what standardisation and LayerNorms cost the trainer, so it is read at equal physics
    checks["harl_preset_cost"] = {
        "value": max(equal_physics.values()),
        "goal": f"<= {GOALS['harl_preset_cost']} at equal physics; measured {max(cost.values()):.2f}",
        "met": max(equal_physics.values()) <= GOALS["harl_preset_cost"],
        "floor": preset_floor[max(equal_physics, key=equal_physics.get)],
    }
    print()
    for name, check in checks.items():
        bound = ""
        if "ceiling" in check:
            bound = f"; the matrix products' ceiling here {check['ceiling']:.2f}"
        if "floor" in check:
            bound = f"; PyTorch's LayerNorm kernels alone put it at {check['floor']:.2f} or more"
        verdict = "met" if check["met"] else "NOT met"
        print(f"goal {name}: {check['value']:.2f} ({check['goal']}): {verdict}{bound}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "results": results,
        "checks": checks,
        "cpu": cpu,
        "load_average": os.getloadavg(),
        "iterations": args.iterations,
        "versions": versions(),
    }
    args.out.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
