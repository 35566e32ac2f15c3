"""MuJoCo's OpenGL backend (the MUJOCO_GL variable), judged only where rendering happens.

MuJoCo reads MUJOCO_GL when it is imported and raises a RuntimeError for a value it does not know, also
in a process that never renders (training, an evaluation without a video). `set_aside()`, called before
anything imports MuJoCo (madpo/envs/__init__.py), moves such a value out of the environment and keeps it;
`problem()`, asked where rendering starts, makes it one line there. A value MuJoCo knows is left alone.
"""

from __future__ import annotations

import os
import platform
import sys

VARIABLE = "MUJOCO_GL"
_set_aside: str | None = None  # the value moved out of the environment, if any


def known_values() -> tuple[str, ...]:
    """The values MuJoCo accepts on this platform (its own list, mujoco/gl_context.py), lower case."""
    values = ("disable", "disabled", "off", "false", "0", "enable", "enabled", "on", "true", "1", "glfw", "")
    system = platform.system()
    if system == "Linux":
        values += ("glx", "egl", "osmesa")
    elif system == "Windows":
        values += ("wgl",)
    elif system == "Darwin":
        values += ("cgl",)
    return values


def _known(value: str) -> bool:
    return value.lower().strip() in known_values()


def set_aside() -> None:
    """Move a MUJOCO_GL that MuJoCo would refuse out of the environment, before MuJoCo is imported."""
    global _set_aside
    value = os.environ.get(VARIABLE)
    if value is None or _known(value) or "mujoco" in sys.modules:
        return
    _set_aside = value
    del os.environ[VARIABLE]


def problem() -> str | None:
    """One line saying what is wrong with MUJOCO_GL for rendering; None when nothing is."""
    value = _set_aside if _set_aside is not None else os.environ.get(VARIABLE)
    if value is None or _known(value):
        return None
    shown = value if len(value) <= 40 else value[:40] + "..."
    return (
        f"{VARIABLE}={shown!r}: not an OpenGL backend MuJoCo knows; set {VARIABLE}=egl or osmesa "
        "(no display) or glfw, or unset it"
    )
