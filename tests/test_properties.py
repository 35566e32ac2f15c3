"""Generated bad input never gets past validation.

Hypothesis builds sweep files and override lists that each carry at least one bad value (wrong type,
out of range, non-finite, unknown key or name, Hydra's ~ and + syntax, undecodable bytes) among valid
ones, and throws them at `madpo sweep --dry-run` and `madpo train`. Each must end with exit code 2 and
one line on stderr, with no traceback, and write nothing.
"""

from __future__ import annotations

import math
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from harness.cli import app
from madpo.config import BOUNDS, COUNT, POSITIVE, SEED, UNIT, Bound

RUNS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
NOT_A_NUMBER = st.sampled_from(["abc", "[1, 2]", "{a: 1}", "true", "''"])


def bad_value(bound: Bound) -> st.SearchStrategy[object]:
    """Values `bound` refuses: non-finite numbers, numbers out of its range, non-integers for integers."""
    refused: list[st.SearchStrategy[object]] = [st.sampled_from([math.nan, math.inf, -math.inf])]
    if bound.low is not None:
        refused.append(st.floats(max_value=bound.low, exclude_max=not bound.open_low, allow_infinity=False))
        if bound.integer:
            refused.append(st.integers(max_value=int(bound.low) - 1))
    if bound.high is not None:
        refused.append(st.floats(min_value=bound.high, exclude_min=not bound.open_high, allow_infinity=False))
        if bound.integer:
            refused.append(st.integers(min_value=int(bound.high) + 1))
    if bound.integer:
        refused.append(st.floats(min_value=1.5, max_value=1e6).filter(lambda x: not float(x).is_integer()))
    # an integral float (2.0) could be read as the integer it equals: leave those out for integer keys
    return st.one_of(*refused).filter(
        lambda v: (
            not bound.admits(v)
            and not (
                bound.integer
                and isinstance(v, float)
                and math.isfinite(v)
                and v.is_integer()
                and bound.admits(int(v))
            )
        )
    )


# Keys a sweep may override (its own fields set algo, env, budget and seed).
OVERRIDABLE = sorted(k for k in BOUNDS if k.startswith(("train.", "log.", "torch_threads")))
VALID_OVERRIDES = st.sampled_from(
    ["train.clip=0.1", "train.gamma=0.98", "log.flush_seconds=1.0", "train.n_envs=4"]
)


@st.composite
def bad_override(draw: st.DrawFn) -> str:
    kind = draw(st.sampled_from(["range", "type", "syntax", "unknown"]))
    if kind == "range":
        key = draw(st.sampled_from([*OVERRIDABLE, "seed"]))
        value = draw(bad_value(BOUNDS[key]))
        return f"{key}={_hydra(value)}"
    if kind == "type":
        return f"{draw(st.sampled_from(OVERRIDABLE))}={draw(NOT_A_NUMBER)}"
    if kind == "syntax":
        key = draw(st.sampled_from(OVERRIDABLE))
        return draw(st.sampled_from([f"~{key}", f"+{key}=1", f"++{key}=1", key, f"+train.new_{key[-3:]}=1"]))
    name = draw(st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=3, max_size=12))
    return draw(
        st.sampled_from([f"train.{name}_x=1", f"algo={name}_x", f"env={name}-1x1", f"{name}.{name}=2"])
    )


def _hydra(value: object) -> str:
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return repr(value)


def one_error_line(result: object) -> None:
    assert result.exit_code == 2, (result.exit_code, result.output)
    assert "Traceback" not in result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("madpo: error: "), result.stderr


@RUNS
@given(
    valid=st.lists(VALID_OVERRIDES, max_size=3),
    bad=bad_override(),
    position=st.integers(min_value=0, max_value=3),
)
def test_train_refuses_any_bad_override_in_one_line(
    tmp_path: Path, valid: list[str], bad: str, position: int
) -> None:
    key = bad.lstrip("+~").split("=")[0]
    valid = [v for v in valid if v.split("=")[0] != key]  # a later valid value for the same key would win
    overrides = [*valid[:position], bad, *valid[position:]]
    run_dir = tmp_path / "run"
    result = CliRunner().invoke(app, ["train", *overrides, "--run-dir", str(run_dir)])
    one_error_line(result)
    assert not run_dir.exists()


GOOD_SWEEP = {
    "name": "gen",
    "budget": "smoke",
    "algorithms": ["happo"],
    "scenarios": ["HalfCheetah-6x1"],
    "seeds": 1,
}


@st.composite
def bad_sweep(draw: st.DrawFn) -> bytes:
    data: dict[str, object] = dict(GOOD_SWEEP)
    kind = draw(st.sampled_from(["override", "seeds", "field", "unknown", "bytes"]))
    if kind == "override":
        key = draw(st.sampled_from(OVERRIDABLE))
        value = draw(st.one_of(bad_value(BOUNDS[key]), NOT_A_NUMBER))
        data["overrides"] = {key: value}
    elif kind == "seeds":
        data["seeds"] = draw(
            st.one_of(
                st.integers(max_value=0),
                st.integers(min_value=10**6, max_value=10**12),  # past the cell limit
                st.lists(st.one_of(bad_value(SEED), st.text(max_size=3)), min_size=1, max_size=3),
            )
        )
    elif kind == "field":
        field = draw(st.sampled_from(["name", "budget", "algorithms", "scenarios"]))
        data[field] = draw(
            st.one_of(st.text(min_size=101, max_size=120), st.integers(), st.just([]), st.just("../x"))
        )
    elif kind == "unknown":
        data[draw(st.sampled_from(["seed", "algorithm", "scenario", "exectuor"]))] = 1
    else:
        return b"name: gen\nbudget: smoke\n" + draw(
            st.binary(min_size=1, max_size=8).map(lambda b: b"\xff" + b)
        )
    return yaml.safe_dump(data, allow_unicode=True).encode()


@RUNS
@given(text=bad_sweep())
def test_sweep_dry_run_refuses_any_bad_sweep_file_in_one_line(tmp_path: Path, text: bytes) -> None:
    path = tmp_path / "gen.yaml"
    path.write_bytes(text)
    results = tmp_path / "results"
    result = CliRunner().invoke(app, ["sweep", str(path), "--dry-run", "--results-dir", str(results)])
    one_error_line(result)
    assert not results.exists()


@settings(max_examples=200, deadline=None)
@given(data=st.data(), bound=st.sampled_from([COUNT, POSITIVE, UNIT, SEED]))
def test_the_generators_make_only_values_the_bounds_refuse(data: st.DataObject, bound: Bound) -> None:
    """The properties above are about bad input: their values must be bad by the bounds' own rule."""
    value = data.draw(bad_value(bound))
    assert not bound.admits(value)
    if bound.integer and isinstance(value, float) and math.isfinite(value) and value.is_integer():
        assert not bound.admits(int(value))
