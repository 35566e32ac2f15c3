"""How the report names things in figures and tables: arms, overridden values, budgets and task lists."""

from __future__ import annotations

from harness.report.runs import RunRecord
from madpo.envs.catalog import MAMUJOCO_SCENARIOS

# How an arm's label names the overrides that set it apart: the paper's symbols where it has them.
OVERRIDE_NAMES = {"algo.sigma": "σ", "algo.lam": "λ"}


def label_of(algorithm: str) -> str:
    """An algorithm's name as the paper writes it (HAPPO); a reference curve's label as its user gave it
    when it has capitals ("DexterousHands HAPPO")."""
    return algorithm.upper() if algorithm == algorithm.lower() else algorithm


def arm_label(run: RunRecord) -> str:
    """'HAPPO', or the algorithm and the overrides that set the run apart: 'MADPO σ=30'."""
    extra = variant_label(run)
    return f"{label_of(run.algorithm)} {extra}" if extra else label_of(run.algorithm)


def variant_label(run: RunRecord) -> str:
    """The overrides that set the run apart, as its arm label names them ('σ=30', 'λ=0.2, σ=3'); '' for
    none. Overrides every run of the report shares, and budget.*, set no run apart (variant_overrides)."""
    return ", ".join(
        f"{OVERRIDE_NAMES.get(k, k.removeprefix('algo.'))}={fmt_value(v)}"
        for k, v in sorted(run.variant_overrides.items())
    )


def fmt_value(value: object) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def steps_label(steps: int) -> str:
    """5e5, 1e6, 2.5e5: the paper's way of writing a budget."""
    exponent = len(str(int(steps))) - 1
    return f"{steps / 10**exponent:g}e{exponent}"


def count_tasks(n: int) -> str:
    """'1 task', '4 tasks'."""
    return f"{n} task" if n == 1 else f"{n} tasks"


def ordered_tasks(tasks: set[str]) -> list[str]:
    """MA-MuJoCo scenarios in the catalogue's order, then any others alphabetically."""
    known = [t for t in MAMUJOCO_SCENARIOS if t in tasks]
    return known + sorted(t for t in tasks if t not in known)
