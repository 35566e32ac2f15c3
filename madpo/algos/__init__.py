"""The algorithm registry: every module in this package registers its classes with `@register`, and so
do the plugins named in MADPO_PLUGINS (madpo/plugins.py; examples/new_algorithm/ is one).

The algorithm modules import torch; they are loaded when an algorithm is first built or listed, so that
`madpo.algos.settings` (read whenever a config is composed) stays torch-free.
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import TYPE_CHECKING, Any

from omegaconf import DictConfig

from madpo import plugins

if TYPE_CHECKING:
    from madpo.algos.base import Algorithm
    from madpo.data import EnvSpec

# Modules that define no algorithm.
_SUPPORT = {"base", "sequential", "settings"}


class UnknownAlgorithm(ValueError):
    """algo.name has a config but no implementation here."""


def _registry() -> dict[str, type[Algorithm]]:
    from madpo.algos.base import REGISTRY

    for module in pkgutil.iter_modules(__path__):
        if module.name not in _SUPPORT:
            importlib.import_module(f"{__name__}.{module.name}")
    plugins.load()  # algorithms registered from outside the package (madpo/plugins.py)
    return REGISTRY


def registered() -> list[str]:
    return sorted(_registry())


def make_algorithm(cfg: DictConfig, spec: EnvSpec, seed: int) -> Algorithm:
    registry = _registry()
    name = cfg.algo.name
    if name not in registry:
        raise UnknownAlgorithm(
            f"algorithm {name!r} is not implemented; implemented: {', '.join(sorted(registry))}"
        )
    return registry[name](cfg, spec, seed)


def __getattr__(name: str) -> Any:
    if name == "Algorithm":  # the base class, for type hints and subclassing
        from madpo.algos.base import Algorithm

        return Algorithm
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
