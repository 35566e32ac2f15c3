"""Fingerprint every algorithm's updates, to show a refactor left them bit-identical.

    PYTHONPATH=<old checkout> python scripts/algo_fingerprint.py write old.pt   # with the old code
    python scripts/algo_fingerprint.py write new.pt                              # with the new code
    python scripts/algo_fingerprint.py compare old.pt new.pt

`write` runs 3 updates of each arm on fixed random batches (tests/test_happo.py's spec) from fixed seeds and
saves every diagnostic and the final state_dict; `compare` says per arm whether both are exactly equal.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import torch

MADPO_SIGMA_1 = ["algo=madpo", "algo.divergence_samples=32", "algo.sigma=1"]
ARMS = {
    "happo": ["algo=happo"],
    "happo_specialization": ["algo=happo", "algo.order=specialization"],
    "hatrpo": ["algo=hatrpo"],
    "mappo": ["algo=mappo"],
    "a2po": ["algo=a2po"],
    "a2po_random": ["algo=a2po", "algo.order=random"],
    "madpo": MADPO_SIGMA_1,
    # two minibatches: the incentive runs its own forward instead of reusing the batch's
    "madpo_minibatches": [
        "algo=madpo",
        "algo.divergence_samples=32",
        "algo.sigma=1",
        "train.num_minibatches=2",
    ],
    "madpo_kl": ["algo=madpo", "algo.divergence_samples=32", "algo.incentive=kl"],
    "madpo_entropy": ["algo=madpo", "algo.divergence_samples=32", "algo.incentive=entropy"],
    "madpo_none": ["algo=madpo", "algo.incentive=none"],
    "madpo_raw": [*MADPO_SIGMA_1, "algo.kernel_actions=raw"],
    "madpo_released": ["algo=madpo_released", "algo.divergence_samples=32"],
}


def write(path: str) -> None:
    import madpo

    # the spec and batches of the tests of the checkout whose madpo is imported (PYTHONPATH picks it)
    sys.path.insert(0, str(Path(madpo.__file__).resolve().parents[1] / "tests"))
    from test_happo import SPEC, random_batch

    from madpo.algos import make_algorithm
    from madpo.config import compose_config

    def batch(seed: int):  # A2PO needs episode ends; values make its order scores differ
        b = random_batch(seed=seed)
        n = b.state.shape[0]
        values = torch.randn(n, generator=torch.Generator().manual_seed(seed + 50))
        return b._replace(dones=(torch.arange(n) % 17 == 16).reshape(8, 8), value_preds=values)

    out = {}
    for name, overrides in ARMS.items():
        torch.manual_seed(11)  # the networks' initial weights come from torch's global generator
        algo = make_algorithm(
            compose_config([*overrides, "train.hidden=[8,8]", "train.actor_lr=0.01"]), SPEC, 3
        )
        out[name] = {"diagnostics": [algo.update(batch(s)) for s in range(3)], "state": algo.state_dict()}
    torch.save(out, path)


def equal(a: Any, b: Any) -> bool:
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


def compare(old: str, new: str) -> int:
    a, b = torch.load(old, weights_only=False), torch.load(new, weights_only=False)
    differing = [name for name in a if name not in b or not equal(a[name], b[name])]
    for name in a:
        print(f"{name:<22} {'differs' if name in differing else 'bit-identical'}")
    return 1 if differing else 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "write":
        write(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        sys.exit(compare(sys.argv[2], sys.argv[3]))
    else:
        sys.exit(__doc__)
