"""Config checking shared by the root config (madpo/config.py) and each algorithm's settings
(madpo/algos/settings.py): the error type, and the type and range a numeric key must have. Torch-free."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


class ConfigError(ValueError):
    """Bad config input; the message is one line naming the key and what is wrong."""


def require(cond: bool, key: str, value: Any, what: str) -> None:
    if not cond:
        raise ConfigError(f"{key}={value!r}: {what}")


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
