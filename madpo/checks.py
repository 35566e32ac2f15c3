"""Config checking shared by the root config (madpo/config.py) and each algorithm's settings
(madpo/algos/settings.py): the error type, and the type and range a numeric key must have. Torch-free."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any


class ConfigError(ValueError):
    """Bad config input; the message is one line naming the key and what is wrong."""


MAX_SHOWN = 80  # characters of a value quoted in an error message


def shown(value: Any) -> str:
    """A value's repr as an error message quotes it: on one line, cut to MAX_SHOWN characters."""
    text = " ".join(repr(value).split())
    return text if len(text) <= MAX_SHOWN else f"{text[:MAX_SHOWN]}... ({len(text):,} characters)"


def require(cond: bool, key: str, value: Any, what: str) -> None:
    if not cond:
        raise ConfigError(f"{key}={shown(value)}: {what}")


@dataclass(frozen=True)
class Bound:
    """The type and range a numeric config key must have; `what` is the message when it does not."""

    integer: bool
    low: float | None = None
    high: float | None = None
    open_low: bool = False  # low itself is excluded
    open_high: bool = False

    def admits(self, value: Any) -> bool:
        if isinstance(value, bool) or not isinstance(value, int if self.integer else (int, float)):
            return False
        if not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.open_low else value < self.low):
            return False
        return self.high is None or (value < self.high if self.open_high else value <= self.high)

    @property
    def what(self) -> str:
        kind = "an integer" if self.integer else "a finite number"
        if self.low is not None and self.high is not None:
            left, right = "(" if self.open_low else "[", ")" if self.open_high else "]"
            return f"must be {kind} in {left}{_num(self.low)}, {_num(self.high)}{right}"
        if self.low is not None:
            return f"must be {kind} {'>' if self.open_low else '>='} {_num(self.low)}"
        return f"must be {kind}"


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


COUNT = Bound(integer=True, low=1)
POSITIVE = Bound(integer=False, low=0, open_low=True)
NONNEGATIVE = Bound(integer=False, low=0)
UNIT = Bound(integer=False, low=0, high=1)
OPEN_UNIT = Bound(integer=False, low=0, high=1, open_low=True, open_high=True)
SEED = Bound(integer=True, low=0, high=2**32 - 1)  # what NumPy's and MuJoCo's seeding accept


# Sizes that allocate memory (or time) in proportion: a typo of a few zeros asks the allocator for
# hundreds of GB. Above these a config is refused unless ALLOW_LARGE is set in the environment, which
# stays outside the resolved config (a key there would change every run's id).
ALLOW_LARGE = "MADPO_ALLOW_LARGE"
LARGE_SIZES: dict[str, int] = {
    "train.n_envs": 4096,  # one MuJoCo MjData per copy
    "train.rollout_steps": 100_000,
    "train.hidden": 8192,  # each layer width: a width-w layer holds w x w weights
    "eval.episodes": 10_000,
    "eval.n_envs": 4096,
    "algo.divergence_samples": 16_384,  # a kernel estimate holds samples x samples values
}
MAX_ROLLOUT = 1_000_000  # train.n_envs x train.rollout_steps: transitions held by one iteration's buffer


def large_allowed() -> bool:
    return os.environ.get(ALLOW_LARGE, "").strip().lower() not in ("", "0", "false", "no")


def require_size(setting: str, size: int, limit: int, what: str = "more than") -> None:
    """Refuse `size` above `limit` unless large sizes are allowed: one line, `setting` ("key=value") first,
    that says how to allow it."""
    if size > limit and not large_allowed():
        raise ConfigError(
            f"{setting}: {what} {limit:,}, the largest size allowed without asking (memory is allocated in "
            f"proportion); set {ALLOW_LARGE}=1 in the environment to allow it"
        )
