"""The algorithm registry: every module in this package registers its classes with `@register`."""

from __future__ import annotations

import importlib
import pkgutil

from omegaconf import DictConfig

from madpo.algos.base import REGISTRY, Algorithm
from madpo.data import EnvSpec

for _module in pkgutil.iter_modules(__path__):
    if _module.name != "base":
        importlib.import_module(f"{__name__}.{_module.name}")


class UnknownAlgorithm(ValueError):
    """algo.name has a config but no implementation here."""


def registered() -> list[str]:
    return sorted(REGISTRY)


def make_algorithm(cfg: DictConfig, spec: EnvSpec, seed: int) -> Algorithm:
    name = cfg.algo.name
    if name not in REGISTRY:
        raise UnknownAlgorithm(
            f"algorithm {name!r} is not implemented; implemented: {', '.join(registered())}"
        )
    return REGISTRY[name](cfg, spec, seed)
