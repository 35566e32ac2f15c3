"""Choices of config values that modules which import torch check too, kept here so that reading or
validating a config (madpo/config.py, every command's start) does not import torch."""

from __future__ import annotations

STD_MODES: tuple[str, ...] = ("exp", "sigmoid")  # how an actor's std is parameterised (madpo/nets.py)
