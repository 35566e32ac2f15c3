"""Per-scenario score normalisation: fixed reference scores (default) or the data's own min and max.

Reference mode maps a scenario's random-policy return to 0 and its reference return to 1, from the
versioned harness/reference_scores.json, so a score does not move when runs or algorithms are
added. Min-max mode uses the lowest and highest return in the report's own data for each scenario;
it changes whenever the data does, and every caption says so.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.report import NORMALIZATIONS

REFERENCE_FILE = Path(__file__).resolve().parent.parent / "reference_scores.json"
MODES = NORMALIZATIONS


class NormalizationError(ValueError):
    """No usable normalisation for a scenario; the message is one line."""


@dataclass(frozen=True)
class Normalizer:
    mode: str
    bounds: dict[str, tuple[float, float]]  # scenario -> (score mapped to 0, score mapped to 1)
    version: str
    extra: str = ""  # the user's reference file read on top of the package's (--reference-scores), if any

    def __call__(self, scenario: str, returns: np.ndarray) -> np.ndarray:
        low, high = self.bounds[scenario]
        return (np.asarray(returns, dtype=float) - low) / (high - low)

    @property
    def label(self) -> str:
        if self.mode == "minmax":
            return "min-max normalised return (each scenario's lowest/highest return in this report's data)"
        also = f", and {self.extra}" if self.extra else ""
        files = f"reference_scores.json v{self.version}{also}"
        return f"normalised return (0 = random policy, 1 = reference; {files})"

    @property
    def short_label(self) -> str:
        return "min-max normalised return" if self.mode == "minmax" else "normalised return"


def load_reference_scores(path: Path = REFERENCE_FILE) -> dict:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise NormalizationError(
            f"{path}: cannot read reference scores ({' '.join(str(exc).split())})"
        ) from None
    if not isinstance(data, dict) or not isinstance(data.get("scenarios"), dict):
        raise NormalizationError(f"{path}: expected an object with a 'scenarios' mapping")
    return data


def reference_normalizer(
    scenarios: list[str], path: Path = REFERENCE_FILE, extra: Path | None = None
) -> Normalizer:
    """Each scenario's (random, reference) returns from `path`, or from `extra` (a file of the user's, read
    on top: its entries replace the package's of the same scenario)."""
    data = load_reference_scores(path)
    own = {} if extra is None else load_reference_scores(extra)["scenarios"]
    values = data["scenarios"] | own
    where = str(path) if extra is None else f"{path} or {extra}"
    bounds = {}
    for scenario in scenarios:
        entry = values.get(scenario)
        if entry is None:
            raise NormalizationError(
                f"no reference scores for scenario {scenario!r} in {where}; add them or use "
                "--normalize minmax"
            )
        source = extra if scenario in own else path  # the file its entry comes from
        try:
            low, high = float(entry["random_return"]), float(entry["reference_return"])
        except (KeyError, TypeError, ValueError):
            raise NormalizationError(
                f"{source}: scenario {scenario!r} needs numeric random_return and reference_return"
            ) from None
        if not high > low:
            raise NormalizationError(
                f"{source}: scenario {scenario!r}: reference_return must exceed random_return"
            )
        bounds[scenario] = (low, high)
    also = "" if extra is None else str(extra)  # as given: a caption names no machine's home directory
    return Normalizer("reference", bounds, str(data.get("version", "?")), also)


def minmax_normalizer(values_by_scenario: dict[str, np.ndarray]) -> Normalizer:
    bounds = {}
    for scenario, values in values_by_scenario.items():
        finite = np.asarray(values, dtype=float)
        finite = finite[np.isfinite(finite)]
        if finite.size == 0:
            raise NormalizationError(f"scenario {scenario!r} has no finite returns to min-max normalise")
        low, high = float(finite.min()), float(finite.max())
        bounds[scenario] = (low, high if high > low else low + 1.0)
    return Normalizer("minmax", bounds, "data")
