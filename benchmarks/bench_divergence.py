"""Bias, spread and cost of the subsampled Eq. 11 estimate against the full 4000-sample batch.

Data: global states of gymnasium's HalfCheetah-v5 (17 dims, the MaMuJoCo HalfCheetah state) from a
rollout with Gaussian actions of std 0.5; two consecutive 4000-step stretches stand for the batches of
iterations k (pi) and k - 1 (pi-bar). Each of the 6 agents has a 1-dim state-dependent Gaussian policy:
mean = a random 17-64-64-1 tanh MLP on standardised states (scaled to a spread of ~0.3), std 0.5 (the
trainer's initial std); pi-bar is the same net with its weights perturbed by 10 %.

Two pairings, as MADPO uses them:
  intra  pi at the iteration-k states vs pi-bar at the iteration-(k-1) states (different state sets)
  inter  agent i's pi vs agent (i-1)'s pi-bar at the same iteration-k states (shared states)

For each sigma and subsample size n, 20 random subsamples (both sides drawn with subsample_indices)
give the mean bias against the full-batch value, the standard deviation, and the cosine between the
subsample's gradient (with respect to pi's actions) and the full-batch gradient at the same samples,
all averaged over the 6 agents. The cost part times, side by side on the same samples, the state side
(StateGrams: once per iteration and pairing, shared by all agents), one gradient step with it
precomputed (forward + backward, as MADPO calls it), the same step with every action kernel built
(the form below sigma 15, where the kernel series does not apply), and the literal Eq. 11 with
autograd, at sigma 10 (kernels either way) and at the paper's 1000 (the series).

Sizes: 250, 500, 1000, 2000 and the configured algo.divergence_samples (madpo/conf/algo/madpo.yaml).
Run: make bench-divergence  (writes results/bench/divergence.json)
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from contextlib import contextmanager
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from madpo.config import compose_config
from madpo.divergence import conditional_cs_divergence, eq11_reference, series, state_grams, subsample_indices

N_AGENTS = 6
ACTION_STD = 0.5
# MADPO at the paper's settings: 6 agents x 5 PPO epochs x 1 minibatch x 2 terms (inter, intra) per
# iteration, and one StateGrams per pairing and iteration, shared by the agents.
ESTIMATES_PER_ITERATION = N_AGENTS * 5 * 2
GRAMS_PER_ITERATION = 2


def halfcheetah_states(n_steps: int, seed: int) -> torch.Tensor:
    """n_steps consecutive global states of HalfCheetah-v5 under N(0, 0.5) actions (clipped)."""
    env = gym.make("HalfCheetah-v5")
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(n_steps):
        states.append(obs)
        obs, _, terminated, truncated, _ = env.step(np.clip(rng.normal(0.0, ACTION_STD, 6), -1.0, 1.0))
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    return torch.as_tensor(np.asarray(states), dtype=torch.float32)


class ActorMean(torch.nn.Module):
    """A random actor-like mean for one 1-dim agent: 17-64-64-1 tanh MLP on standardised states."""

    def __init__(self, state_mean: torch.Tensor, state_std: torch.Tensor, generator: torch.Generator):
        super().__init__()
        self.register_buffer("shift", state_mean)
        self.register_buffer("scale", state_std)
        sizes = [state_mean.shape[0], 64, 64, 1]
        self.weights = [
            torch.randn(o, i, generator=generator) / i**0.5 for i, o in zip(sizes, sizes[1:], strict=False)
        ]

    def perturbed(self, relative: float, generator: torch.Generator) -> ActorMean:
        other = ActorMean(self.shift, self.scale, generator)
        other.weights = [w * (1 + relative * torch.randn(w.shape, generator=generator)) for w in self.weights]
        return other

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        x = (states - self.shift) / self.scale
        for w in self.weights[:-1]:
            x = torch.tanh(x @ w.T)
        return 0.3 * torch.tanh(x @ self.weights[-1].T)


def make_data(batch: int, seed: int) -> dict:
    states = halfcheetah_states(2 * batch + 500, seed)[500:]  # drop the first steps after reset
    states_q, states_p = states[:batch], states[batch:]
    gen = torch.Generator().manual_seed(seed)
    mean, std = states.mean(0), states.std(0).clamp_min(1e-3)
    actors = [ActorMean(mean, std, gen) for _ in range(N_AGENTS)]
    previous = [actor.perturbed(0.1, gen) for actor in actors]

    def act(net, s):
        return (net(s) + ACTION_STD * torch.randn(s.shape[0], 1, generator=gen)).detach()

    with torch.no_grad():
        return {
            "states_p": states_p,
            "states_q": states_q,
            # intra: agent i now (iteration-k states) vs agent i before (iteration-(k-1) states)
            "intra": [(act(a, states_p), act(b, states_q)) for a, b in zip(actors, previous, strict=True)],
            # inter: agent i vs the agent updated before it, both at the iteration-k states
            "inter": [(act(actors[i], states_p), act(actors[i - 1], states_p)) for i in range(N_AGENTS)],
        }


def value_and_grad(states_p, actions_p, states_q, actions_q, sigma, grams) -> tuple[float, torch.Tensor]:
    actions = actions_p.clone().requires_grad_(True)
    value = conditional_cs_divergence(states_p, actions, states_q, actions_q, sigma, state_grams=grams)
    value.backward()
    return value.item(), actions.grad[:, 0]


def pairing_states(data: dict, pairing: str, idx_p: torch.Tensor, idx_q: torch.Tensor):
    """pi's and pi-bar's states for a pairing, and the indices of pi-bar's samples."""
    states_p = data["states_p"][idx_p]
    if pairing == "inter":
        return states_p, states_p, idx_p  # shared states: pi-bar's samples are at the same indices
    return states_p, data["states_q"][idx_q], idx_q


def measure_bias(data: dict, sizes: list[int], sigmas: list[float], reps: int, seed: int) -> list[dict]:
    batch = len(data["states_p"])
    everything = torch.arange(batch)
    rows = []
    for pairing in ("intra", "inter"):
        for sigma in sigmas:
            sp, sq, idx_q = pairing_states(data, pairing, everything, everything)
            grams = state_grams(sp, sq, sigma)
            full = [value_and_grad(sp, ap, sq, aq[idx_q], sigma, grams) for ap, aq in data[pairing]]
            del grams
            full_values = torch.tensor([value for value, _ in full], dtype=torch.float64)
            for n in sizes:
                gen = torch.Generator().manual_seed(seed + n)
                values, cosines = [], []  # [reps][agents]
                for _ in range(reps):
                    idx_p = subsample_indices(batch, n, gen)
                    sp, sq, idx_q = pairing_states(data, pairing, idx_p, subsample_indices(batch, n, gen))
                    grams = state_grams(sp, sq, sigma)
                    rep_values, rep_cosines = [], []
                    for (ap, aq), (_, full_grad) in zip(data[pairing], full, strict=True):
                        value, grad = value_and_grad(sp, ap[idx_p], sq, aq[idx_q], sigma, grams)
                        rep_values.append(value)
                        rep_cosines.append(float(torch.cosine_similarity(grad, full_grad[idx_p], dim=0)))
                    values.append(rep_values)
                    cosines.append(rep_cosines)
                per_agent = torch.tensor(values, dtype=torch.float64)
                bias = float((per_agent.mean(0) - full_values).mean())
                std = float(per_agent.std(0).mean())
                full_mean = float(full_values.mean())
                rows.append(
                    {
                        "pairing": pairing,
                        "sigma": sigma,
                        "n": n,
                        "full_batch_value": full_mean,
                        "mean_bias": bias,
                        "relative_bias": bias / full_mean,
                        "std": std,
                        "relative_std": std / full_mean,
                        "grad_cosine": statistics.fmean(c for rep in cosines for c in rep),
                        "full_batch_per_agent": full_values.tolist(),
                    }
                )
                print_bias_row(rows[-1])
    return rows


def best_times(fns: list, reps: int) -> list[float]:
    """The fastest of reps calls of each fn, in seconds, the fns interleaved round by round so that
    they share whatever else the machine is doing (the least disturbed call is the best estimate)."""
    best = [float("inf")] * len(fns)
    for _ in range(reps):
        for k, fn in enumerate(fns):
            start = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - start)
    return best


@contextmanager
def kernels_built():
    """Every estimate in its kernel form (the kernel series off), to time it beside the series."""
    saved = series.MAX_EXPONENT
    series.MAX_EXPONENT = 0.0
    try:
        yield
    finally:
        series.MAX_EXPONENT = saved


def time_one_size(sp, ap, sq, aq, sigma: float, reps: int) -> list[float]:
    """Best seconds for StateGrams, a gradient step with them, the same step with every kernel built (as
    below the series' sigma), and a gradient step of the literal Eq. 11."""
    grams = state_grams(sp, sq, sigma, actions_q=aq)
    with kernels_built():
        kernel_grams = state_grams(sp, sq, sigma, actions_q=aq)

    def step() -> None:
        actions = ap.clone().requires_grad_(True)
        conditional_cs_divergence(sp, actions, sq, aq, sigma, state_grams=grams).backward()

    def kernel_step() -> None:
        actions = ap.clone().requires_grad_(True)
        with kernels_built():
            conditional_cs_divergence(sp, actions, sq, aq, sigma, state_grams=kernel_grams).backward()

    def reference() -> None:
        actions = ap.clone().requires_grad_(True)
        eq11_reference(sp, actions, sq, aq, sigma).backward()

    return best_times([lambda: state_grams(sp, sq, sigma, actions_q=aq), step, kernel_step, reference], reps)


def measure_cost(data: dict, sizes: list[int], sigma: float, reps: int, seed: int) -> list[dict]:
    rows = []
    gen = torch.Generator().manual_seed(seed)
    batch = len(data["states_p"])
    for n in sizes:
        idx_p, idx_q = subsample_indices(batch, n, gen), subsample_indices(batch, n, gen)
        ap, aq = data["intra"][0][0][idx_p], data["intra"][0][1][idx_q]
        grams_s, step_s, kernel_step_s, reference_s = time_one_size(
            data["states_p"][idx_p], ap, data["states_q"][idx_q], aq, sigma, reps
        )
        rows.append(
            {
                "n": n,
                "sigma": sigma,
                "ms_state_grams": 1e3 * grams_s,
                "ms_per_estimate": 1e3 * step_s,
                "ms_per_estimate_kernels": 1e3 * kernel_step_s,
                "kernels_over_estimate": kernel_step_s / step_s,
                "ms_per_estimate_eq11_reference": 1e3 * reference_s,
                "speedup_vs_reference": reference_s / step_s,
                "ms_per_iteration": 1e3 * (ESTIMATES_PER_ITERATION * step_s + GRAMS_PER_ITERATION * grams_s),
                "ms_per_iteration_eq11_reference": 1e3 * ESTIMATES_PER_ITERATION * reference_s,
            }
        )
        print_cost_row(rows[-1])
    return rows


BIAS_HEADER = (
    f"{'pairing':7} {'sigma':>6} {'n':>5} {'D(full)':>10} {'bias':>10} {'bias/D':>8} "
    f"{'std':>9} {'std/D':>7} {'grad cos':>8}"
)
COST_HEADER = (
    f"{'sigma':>6} {'n':>5} {'ms grams':>9} {'ms/step':>8} {'kernels':>8} {'(ratio)':>8} {'ms Eq.11':>9} "
    f"{'speedup':>8} {'ms/iter':>8} {'Eq.11 ms/iter':>13}"
)


def print_bias_row(row: dict) -> None:
    print(
        f"{row['pairing']:7} {row['sigma']:>6g} {row['n']:>5} {row['full_batch_value']:>10.3e} "
        f"{row['mean_bias']:>+10.2e} {row['relative_bias']:>+8.1%} {row['std']:>9.2e} "
        f"{row['relative_std']:>7.1%} {row['grad_cosine']:>8.3f}",
        flush=True,
    )


def print_cost_row(row: dict) -> None:
    print(
        f"{row['sigma']:>6g} {row['n']:>5} {row['ms_state_grams']:>9.1f} {row['ms_per_estimate']:>8.2f} "
        f"{row['ms_per_estimate_kernels']:>8.2f} {row['kernels_over_estimate']:>7.1f}x "
        f"{row['ms_per_estimate_eq11_reference']:>9.2f} {row['speedup_vs_reference']:>7.1f}x "
        f"{row['ms_per_iteration']:>8.0f} {row['ms_per_iteration_eq11_reference']:>13.0f}",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=4000)
    parser.add_argument(
        "--sizes",
        type=int,
        nargs="+",
        default=None,
        help="default: 250 500 1000 2000 and the configured default",
    )
    parser.add_argument("--sigmas", type=float, nargs="+", default=[1.0, 10.0, 1000.0])
    parser.add_argument("--reps", type=int, default=20)
    parser.add_argument("--timing-reps", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/bench/divergence.json"))
    args = parser.parse_args()
    if args.sizes is None:
        configured = int(compose_config(["algo=madpo"]).algo.divergence_samples)
        args.sizes = sorted({configured, 250, 500, 1000, 2000})
    if min(args.sizes) < 2 or max(args.sizes) > args.batch:
        parser.error(f"--sizes must lie in [2, --batch={args.batch}]")
    if min(args.sigmas) <= 0:
        parser.error("--sigmas must be positive")
    torch.set_num_threads(1)
    started = time.perf_counter()
    data = make_data(args.batch, args.seed)
    print(f"Eq. 11 on HalfCheetah-v5 states, {N_AGENTS} agents x 1-dim actions: a subsample of n per side vs")
    print(f"the full {args.batch}-sample batch (mean over agents; std over {args.reps} subsamples)")
    print(BIAS_HEADER)
    bias_rows = measure_bias(data, args.sizes, args.sigmas, args.reps, args.seed)
    print(
        f"\nCost, 1 thread, best of {args.timing_reps}: StateGrams, one gradient step with them, the literal"
    )
    print("Eq. 11 (autograd), and the step with every action kernel built ('kernels': the form below")
    print("sigma 15; at the paper's sigma the estimator uses the kernel series, madpo/divergence/series.py);")
    print("ms/iter = MADPO per iteration at the paper's settings")
    print(
        f"({ESTIMATES_PER_ITERATION} steps + {GRAMS_PER_ITERATION} StateGrams; "
        f"the literal form: {ESTIMATES_PER_ITERATION} steps)"
    )
    print(COST_HEADER)
    cost_rows = [
        row
        for sigma in (10.0, 1000.0)
        for row in measure_cost(data, args.sizes, sigma, args.timing_reps, args.seed)
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    args.out.write_text(
        json.dumps({"settings": settings, "bias": bias_rows, "cost": cost_rows}, indent=1) + "\n"
    )
    print(f"wrote {args.out} ({time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
