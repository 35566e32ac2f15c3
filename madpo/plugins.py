"""User code from outside the package: the modules named in the environment variable MADPO_PLUGINS.

    MADPO_PLUGINS=examples/new_scenario/reacher.py madpo train env=Reacher2d-2x1 budget=smoke

MADPO_PLUGINS holds module names (`mypackage.myalgo`, imported from sys.path) or paths of .py files
(relative to the current directory), separated by os.pathsep (':' here, as in PYTHONPATH). They are
imported once, on the first lookup in a registry: the scenario catalog (madpo.envs.catalog), the algorithm
registry (madpo.algos) or the config tree (madpo.config). A plugin module registers what it adds as the
package's own modules do (`@scenario_family` on a vector env class, `@settings` and `@register` on an
algorithm's classes) and names its config groups (conf/env/<scenario>.yaml, conf/algo/<name>.yaml) with
`add_config_dir`. The variable is read by every process that composes or builds a run (madpo train, eval,
a sweep's workers), so set it wherever those run. A run records the entries it was trained with in its
plugins.json (file paths made absolute), and `madpo eval` loads those when the variable is unset.

Nothing here imports more than the standard library: with MADPO_PLUGINS unset, loading costs nothing.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
from pathlib import Path

ENV_VAR = "MADPO_PLUGINS"

_config_dirs: list[Path] = []
_loaded: list[str] | None = None  # the entries imported, once load() has run


class PluginError(ImportError):
    """A plugin named in MADPO_PLUGINS cannot be imported; the message is one line."""


def add_config_dir(path: str | Path) -> None:
    """Search `path` for config groups too (its algo/, env/, ... beside madpo/conf's), after madpo/conf."""
    path = Path(path).resolve()
    if not path.is_dir():
        raise PluginError(f"{path}: a plugin's config directory must exist")
    if path not in _config_dirs:
        _config_dirs.append(path)


def config_dirs() -> list[Path]:
    """The config directories the plugins added, in the order they were added."""
    load()
    return list(_config_dirs)


def entries() -> list[str]:
    """The plugins MADPO_PLUGINS names, in order."""
    return [entry.strip() for entry in os.environ.get(ENV_VAR, "").split(os.pathsep) if entry.strip()]


def is_path(entry: str) -> bool:
    """Whether an entry names a .py file (imported from its path) rather than a module (from sys.path)."""
    return entry.endswith(".py") or os.sep in entry or "/" in entry


def load() -> list[str]:
    """Import every plugin once (later calls return at once); returns the entries imported."""
    global _loaded
    if _loaded is not None:
        return _loaded
    _loaded = []  # before importing: a plugin's own registry lookups must not load it again
    try:
        for entry in entries():
            _import(entry)
            _loaded.append(entry)
    except PluginError:
        _loaded = None  # the next lookup says so again
        raise
    return _loaded


def _import(entry: str) -> None:
    try:
        if is_path(entry):
            path = Path(entry).resolve()
            if not path.is_file():
                raise FileNotFoundError(f"no such file {path}")
            digest = hashlib.sha1(str(path).encode()).hexdigest()[:8]  # two plugins may share a file name
            name = f"madpo_plugin_{path.stem}_{digest}"
            if name in sys.modules:  # imported by an earlier load() that a later entry failed
                return
            spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module  # before running it: dataclasses and pickling look their module up
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[name]
                raise
        else:
            importlib.import_module(entry)
    except Exception as exc:
        detail = " ".join(f"{type(exc).__name__}: {exc}".split())
        raise PluginError(f"{ENV_VAR}: cannot import plugin {entry!r} ({detail})") from exc
