"""`madpo train -m k=a,b k2=x,y`: Hydra's multirun as an ad-hoc sweep, and the run directory's name.

The overrides become a sweep file (algo= as its algorithms, env= as its scenarios, seed= as its seeds,
budget= as its budget, every other key a crossed axis when it lists several values, else an override);
the sweep is named after the overrides, so running the same command again finds the same cells and
resumes them. Values are split on top-level commas only: `train.hidden=[16,16]` is one value.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path
from typing import Any

# Keys a sweep file sets through its own fields.
FIELDS = {"algo": "algorithms", "env": "scenarios", "seed": "seeds"}
RANGE_RE = re.compile(r"^range\(\s*(-?\d+)\s*,\s*(-?\d+)\s*(?:,\s*(-?\d+)\s*)?\)$")
NAME_PREFIX = "train-"
READABLE_LENGTH = 60  # the readable part of an ad-hoc sweep's name; a hash of the overrides follows


class MultirunError(ValueError):
    """Overrides that cannot make a sweep; the message is one line."""


def split_values(value: str) -> list[str]:
    """`a,b` -> [a, b]; commas inside brackets, braces, parentheses or quotes do not split."""
    if RANGE_RE.match(value.strip()):
        start, stop, step = RANGE_RE.match(value.strip()).groups()
        return [str(v) for v in range(int(start), int(stop), int(step or 1))]
    items, depth, quote, current = [], 0, "", []
    for char in value:
        if quote:
            quote = "" if char == quote else quote
        elif char in "'\"":
            quote = char
        elif char in "([{":
            depth += 1
        elif char in ")]}":
            depth -= 1
        elif char == "," and depth == 0:
            items.append("".join(current))
            current = []
            continue
        current.append(char)
    items.append("".join(current))
    return items


def sweep_lists(overrides: list[str]) -> list[str]:
    """The overrides that list several values (`algo=happo,mappo`, `seed=range(1,4)`)."""
    listed = []
    for item in overrides:
        _, sep, value = item.partition("=")
        if sep and len(split_values(value)) > 1:
            listed.append(item)
    return listed


def overrides_hash(overrides: list[str] | tuple[str, ...]) -> str:
    """A short hash of the overrides, in any order."""
    text = "\n".join(sorted(overrides))
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def default_run_dir(algo: str, env: str, seed: int, overrides: list[str] | tuple[str, ...] = ()) -> Path:
    """results/train/<algo>-<env>-s<seed>, then `-<hash>` of the overrides beyond algo, env and seed.

    So a run with another override gets its own directory; the plain run keeps the bare name.
    """
    rest = [o for o in overrides if o.partition("=")[0].strip() not in ("algo", "env", "seed")]
    suffix = f"-{overrides_hash(rest)}" if rest else ""
    return Path("results/train") / f"{algo}-{env}-s{seed}{suffix}"


def sweep_name(overrides: list[str]) -> str:
    """`train-algo-happo.mappo-seed-1.2-<hash>`: readable, a valid sweep name, unique to the overrides."""
    readable = "-".join(
        f"{key}-{'.'.join(split_values(value))}"
        for key, _, value in (o.partition("=") for o in sorted(overrides))
    )
    readable = (
        re.sub(r"[^A-Za-z0-9._-]+", "_", re.sub(r"[\[\](){}'\" ]", "", readable))
        .strip("._-")[:READABLE_LENGTH]
        .rstrip("._-")
    )
    return f"{NAME_PREFIX}{readable}-{overrides_hash(overrides)}" if readable else NAME_PREFIX.rstrip("-")


def _value(text: str) -> Any:
    import yaml

    try:
        return yaml.safe_load(text) if text.strip() else text
    except yaml.YAMLError:
        return text


def sweep_text(overrides: list[str], defaults: dict[str, Any]) -> tuple[str, str]:
    """(name, sweep file text) for `madpo train -m OVERRIDES`; `defaults` gives algo, env, seed, budget."""
    import yaml

    data: dict[str, Any] = {
        "name": sweep_name(overrides),
        "budget": defaults["budget"],
        "algorithms": [defaults["algo"]],
        "scenarios": [defaults["env"]],
        "seeds": [int(defaults["seed"])],
    }
    axes: dict[str, list[Any]] = {}
    single: dict[str, Any] = {}
    for item in overrides:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise MultirunError(f"{item!r}: not an override; give key=value (or key=a,b to sweep it)")
        values = split_values(value)
        if key == "budget":
            if len(values) > 1:
                raise MultirunError(f"{item}: a -m sweep runs one budget; run one sweep per budget")
            data["budget"] = values[0].strip()
        elif key in FIELDS:
            names = [v.strip() for v in values]
            data[FIELDS[key]] = [_seed(key, item, v) for v in names] if key == "seed" else names
        elif len(values) > 1:
            axes[key] = [_value(v) for v in values]
        else:
            single[key] = _value(values[0])
    if axes:
        data["axes"] = axes
    if single:
        data["overrides"] = single
    header = f"# made by: madpo train -m {' '.join(overrides)}\n"
    return data["name"], header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def _seed(key: str, item: str, value: str) -> int:
    try:
        return int(value)
    except ValueError:
        raise MultirunError(f"{item}: {key} must be integers, got {value!r}") from None


def write_sweep(overrides: list[str], defaults: dict[str, Any], results_dir: Path) -> Path:
    """Write the ad-hoc sweep's file to results/<name>/sweep.yaml (what `madpo sweep` would copy there)."""
    from harness import runstate

    name, text = sweep_text(overrides, defaults)
    path = Path(results_dir) / name / runstate.SWEEP_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        runstate.write_text_atomic(path, text)
    return path
