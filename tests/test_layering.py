"""The rooms of the code base and what each may import (docs/architecture.md), read from the source itself.

- madpo/ (the learning code) imports nothing of harness/, benchmarks/ or tests/;
- harness/ (experiment management) reaches the learning code only through its public entries: never an
  algorithm, a network or the estimator;
- benchmarks/ and tests/ may use both.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# The madpo modules harness/ may import: configs, scenario names and dims, metric names, the metric sink, the
# one training entry (train_run and what it raises), policy playback for `madpo eval`, file names, and the
# plugins' error.
HARNESS_MAY_USE = (
    "madpo",  # the package itself, for __version__
    "madpo.checks",
    "madpo.config",
    "madpo.envs",
    "madpo.envs.catalog",
    "madpo.envs.info",
    "madpo.metrics",
    "madpo.playback",
    "madpo.plugins",
    "madpo.run_files",
    "madpo.sink",
    "madpo.train",
)


def imported_modules(path: Path) -> set[str]:
    """Every module a file imports, at any depth (imports inside functions count too)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found |= {f"{node.module}.{alias.name}" for alias in node.names if node.module == "madpo"}
    return found


def sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def test_the_learning_code_imports_nothing_above_it() -> None:
    offending = {
        str(path.relative_to(ROOT)): sorted(
            m for m in imported_modules(path) if m.split(".")[0] in ("harness", "benchmarks", "tests")
        )
        for path in sources("madpo")
    }
    assert {path: mods for path, mods in offending.items() if mods} == {}


def test_the_harness_reaches_the_learning_code_only_through_its_entries() -> None:
    offending: dict[str, list[str]] = {}
    for path in sources("harness"):
        used = [
            m
            for m in imported_modules(path)
            if m.split(".")[0] == "madpo" and m not in HARNESS_MAY_USE and not m.startswith("madpo.__")
        ]
        if used:
            offending[str(path.relative_to(ROOT))] = sorted(used)
    assert offending == {}


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from madpo.algos.madpo import MADPO\n", {"madpo.algos.madpo"}),
        ("def f():\n    import harness.sweep\n", {"harness.sweep"}),
        ("from madpo import nets, metrics\n", {"madpo", "madpo.nets", "madpo.metrics"}),
    ],
)
def test_the_import_reader_sees_every_kind_of_import(tmp_path: Path, source: str, expected: set[str]) -> None:
    path = tmp_path / "example.py"
    path.write_text(source)
    assert imported_modules(path) == expected
