"""Bias and spread of the released preset's divergence on a subsample, against the whole 4000-sample batch.

    make bench-released-subset   (or: python benchmarks/bench_released_subset.py --iterations 3)

algo=madpo_released builds its Gram matrices on algo.divergence_samples of the batch (1000 by default)
where the authors' code uses all 4000. This trains the preset on HalfCheetah-6x1 for a few iterations,
collects one more batch, and estimates on it, as madpo/algos/madpo_released.py does (observations as
states, per-dimension log-probs as "actions", sigma 1, bits):
  inter  agent i against agent i-1 (each on its own samples; independent subsets for the two sides)
  intra  agent i against an actor built with its own random initialisation (the released code's
         old_actor before its first copy; the one-step-earlier copy later is far closer)
For each subsample size, `--reps` draws give the mean relative bias against the whole-batch value and the
relative spread, averaged over agents. Writes results/bench/released_subset.json.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
from pathlib import Path

import torch

from madpo.algos.base import make_actor
from madpo.config import compose_config
from madpo.divergence import conditional_cs_divergence, state_grams, subsample_indices
from madpo.train import build, run_iteration, versions


def estimate(obs_p, lp_p, obs_q, lp_q, sigma: float) -> float:
    grams = state_grams(obs_p, obs_q, sigma, actions_q=lp_q)
    return conditional_cs_divergence(obs_p, lp_p, obs_q, lp_q, sigma, state_grams=grams).item() / math.log(
        2.0
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=3, help="training iterations before the batch")
    parser.add_argument("--sizes", type=int, nargs="+", default=[250, 500, 1000, 2000])
    parser.add_argument("--reps", type=int, default=10)
    parser.add_argument("--out", type=Path, default=Path("results/bench/released_subset.json"))
    args = parser.parse_args()
    if args.iterations < 0 or args.reps < 2 or min(args.sizes) < 2:
        parser.error("--iterations must be >= 0, --reps >= 2 and every size >= 2")
    cfg = compose_config(["algo=madpo_released", "env=HalfCheetah-6x1", "torch_threads=1"])
    venv, algo, collector = build(cfg)
    try:
        collector.set_current(*venv.reset())
        for iteration in range(args.iterations):
            run_iteration(cfg, algo, collector, iteration)
        collector.collect(algo, 0)
    finally:
        venv.close()
    batch = collector.buffer.batch(algo.value_norm.denormalize, cfg.train.gamma, cfg.train.gae_lambda)
    sigma, n_total = float(cfg.algo.sigma), batch.state.shape[0]
    torch.manual_seed(0)
    unrelated = [make_actor(cfg, algo.spec) for _ in algo.actors]
    with torch.no_grad():
        lp = [a.log_prob_per_dim(batch.obs[i], batch.actions[i]) for i, a in enumerate(algo.actors)]
        lp_unrelated = [a.log_prob_per_dim(batch.obs[i], batch.actions[i]) for i, a in enumerate(unrelated)]
    pairings = {
        "inter": [
            (i, batch.obs[i], lp[i], batch.obs[i - 1], lp[i - 1]) for i in range(1, algo.spec.n_agents)
        ],
        "intra": [(i, batch.obs[i], lp[i], batch.obs[i], lp_unrelated[i]) for i in range(algo.spec.n_agents)],
    }
    gen = torch.Generator().manual_seed(1)
    rows = []
    print(
        f"released preset, HalfCheetah-6x1 after {args.iterations} iterations, batch {n_total}, "
        f"sigma {sigma:g}"
    )
    print(f"  {'term':<6} {'n':>5} {'whole batch (bits)':>19} {'rel. bias':>10} {'rel. spread':>12}")
    for term, cases in pairings.items():
        full = {i: estimate(op, lpp, oq, lpq, sigma) for i, op, lpp, oq, lpq in cases}
        for n in args.sizes:
            bias, spread = [], []
            for i, op, lpp, oq, lpq in cases:
                values = []
                for _ in range(args.reps):
                    p = subsample_indices(n_total, n, gen)
                    q = subsample_indices(n_total, n, gen) if term == "inter" else p
                    values.append(estimate(op[p], lpp[p], oq[q], lpq[q], sigma))
                bias.append(statistics.mean(values) / full[i] - 1.0)
                spread.append(statistics.stdev(values) / abs(full[i]))
            row = {
                "term": term,
                "n": n,
                "whole_batch_mean_bits": statistics.mean(full.values()),
                "relative_bias": statistics.mean(bias),
                "relative_spread": statistics.mean(spread),
            }
            rows.append(row)
            print(
                f"  {term:<6} {n:>5} {row['whole_batch_mean_bits']:>19.4g} {row['relative_bias']:>+10.1%} "
                f"{row['relative_spread']:>12.1%}"
            )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    payload = {"rows": rows, "iterations": args.iterations, "reps": args.reps, "versions": versions()}
    args.out.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
