"""`--only KEY=VALUES`: a slice of a sweep's cells by algo, env, grid or seed, for `madpo sweep` (run a
slice now, the rest later) and `madpo report` (report the finished part of a study)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TypeVar

ONLY_KEYS = ("algo", "env", "grid", "seed")

T = TypeVar("T")


class SliceError(ValueError):
    """A bad --only item; the message is one line naming it."""


def parse(only: Sequence[str]) -> dict[str, set[str]]:
    """{key: the values it allows} from `KEY=V1,V2` items (a key given twice allows what both allow).
    Raises SliceError for an item that is not KEY=VALUE[,VALUE...] or a key outside ONLY_KEYS."""
    wanted: dict[str, set[str]] = {}
    for item in only:
        key, sep, values = item.partition("=")
        key = key.strip()
        chosen = {v.strip() for v in values.split(",") if v.strip()}
        if not sep or not chosen:
            raise SliceError(f"--only {item!r}: expected KEY=VALUE[,VALUE...], e.g. env=HalfCheetah-2x3")
        if key not in ONLY_KEYS:
            raise SliceError(f"--only {item!r}: unknown key {key!r}; valid keys: {', '.join(ONLY_KEYS)}")
        wanted[key] = wanted[key] & chosen if key in wanted else chosen
    return wanted


def matches(value_of: Callable[[str], object], wanted: dict[str, set[str]]) -> bool:
    """Whether a thing whose value of a key is `value_of(key)` has one of the allowed values of each key."""
    return all(_text(value_of(key)) in values for key, values in wanted.items())


def select(
    things: Sequence[T], only: Sequence[str], value_of: Callable[[T, str], object], what: str = "cell"
) -> list[T]:
    """The things whose value of each key of `only` is one of its values (every key must match), in order.

    `value_of(thing, key)` gives a thing's value of one of ONLY_KEYS (None: it has none). Raises SliceError
    for a bad item (parse), a value no thing has, or keys that no thing matches together.
    """
    wanted = parse(only)
    for item in only:  # each value must be one some thing has: a typo would otherwise select nothing
        key, _, values = item.partition("=")
        key = key.strip()
        present = {_text(value_of(thing, key)) for thing in things}
        missing = sorted({v.strip() for v in values.split(",") if v.strip()} - present, key=_natural)
        if missing:
            shown = ", ".join(sorted((p for p in present if p), key=_natural)) or "none"
            raise SliceError(
                f"--only {item!r}: no {what} has {key} {', '.join(missing)}; its values: {shown}"
            )
    selected = [t for t in things if matches(lambda key, t=t: value_of(t, key), wanted)]
    if not selected:
        raise SliceError(f"--only {' '.join(only)}: no {what} matches all of them")
    return selected


def _text(value: object) -> str:
    return "" if value is None else str(value)


def _natural(value: str) -> tuple[int, int | str]:
    return (0, int(value)) if value.isdigit() else (1, value)
