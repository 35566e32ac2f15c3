"""Weights & Biases as a MetricSink: `madpo train --wandb` and `madpo sweep --wandb`.

One W&B run per training run: named by its sweep cell id (a lone `madpo train`: its run directory's name),
grouped by its sweep, with the resolved config as the run's config and every numeric field of the
iteration, episode and eval records as "<topic>/<field>" at the record's env steps (the TensorBoard view's
tags, harness.tensorboard.scalars). run.mcap stays the record of truth.

The run is made when the first record arrives, so the trainer's config and the sweep's cell metadata are
known by then. Where the files go: $WANDB_DIR when it is set, else the run directory (its wandb/ folder).
The mode: $WANDB_MODE when it is set; else offline when W&B cannot be reached or no API key is configured,
so that `wandb sync <run dir>/wandb/offline-run-*` uploads the run later; else online. The project:
$WANDB_PROJECT, else "madpo". Needs the wandb extra (pip install 'madpo[wandb]').
"""

from __future__ import annotations

import hashlib
import netrc
import os
import socket
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import yaml

from harness.tensorboard import STEP_FIELD, scalars
from madpo.sink import MetricSink

DEFAULT_PROJECT = "madpo"
DEFAULT_HOST = "https://api.wandb.ai"


class WandbUnavailable(RuntimeError):
    """--wandb without the wandb package; the message is one line."""


def check_installed() -> None:
    try:
        import wandb  # noqa: F401
    except ImportError:
        raise WandbUnavailable("--wandb needs the wandb package: pip install 'madpo[wandb]'") from None


def _has_api_key(host: str) -> bool:
    if os.environ.get("WANDB_API_KEY"):
        return True
    try:
        return netrc.netrc().authenticators(urlparse(host).hostname or "") is not None
    except (OSError, netrc.NetrcParseError):
        return False


def _reachable(host: str, timeout: float = 3.0) -> bool:
    parsed = urlparse(host)
    port = parsed.port or (443 if parsed.scheme != "http" else 80)
    try:
        with socket.create_connection((parsed.hostname or "", port), timeout=timeout):
            return True
    except OSError:
        return False


def choose_mode() -> str | None:
    """None (leave it to $WANDB_MODE), "offline" (no network, or no key to send with) or "online"."""
    if os.environ.get("WANDB_MODE"):
        return None
    host = os.environ.get("WANDB_BASE_URL", DEFAULT_HOST)
    return "online" if _has_api_key(host) and _reachable(host) else "offline"


class WandbSink:
    """A MetricSink logging to one W&B run (see the module's docstring)."""

    def __init__(self, run_dir: Path, name: str | None = None, group: str | None = None) -> None:
        self.run_dir = Path(run_dir)
        self.name = name
        self.group = group
        self.config: dict[str, Any] = {}
        self.run: Any = None

    def begin(self, start_iteration: int) -> None:
        pass  # W&B keeps what an interrupted attempt logged; a resumed run continues the same W&B run

    def set_metadata(self, name: str, data: dict[str, str]) -> None:
        if name == "config" and "yaml" in data:
            self.config = yaml.safe_load(data["yaml"]) or {}
        elif name == "cell":
            self.name = data.get("cell_id") or self.name
            self.group = data.get("sweep") or self.group

    def _start(self) -> Any:
        import wandb

        name = self.name or self.run_dir.name
        # the same run directory continues the same W&B run when it resumes
        run_id = hashlib.sha1(str(self.run_dir.resolve()).encode()).hexdigest()[:16]
        directory = None if os.environ.get("WANDB_DIR") else str(self.run_dir)
        mode = choose_mode()
        return wandb.init(
            project=os.environ.get("WANDB_PROJECT", DEFAULT_PROJECT),
            name=name,
            group=self.group,
            config=self.config,
            id=run_id,
            resume="allow",
            dir=directory,
            reinit="create_new",
            **({} if mode is None else {"mode": mode}),
            settings=wandb.Settings(console="off", silent=True),
        )

    def write(self, topic: str, record: dict[str, Any]) -> None:
        if self.run is None:
            self.run = self._start()
        values = scalars(topic, record)
        if not values:
            return
        step = record.get(STEP_FIELD)
        if isinstance(step, int | float) and not isinstance(step, bool):
            self.run.log(values, step=int(step))
        else:
            self.run.log(values)

    def flush(self) -> None:
        pass  # wandb writes its files from its own process as it goes

    def close(self) -> None:
        if self.run is not None:
            self.run.finish()
            self.run = None


def with_wandb(
    sink: MetricSink, run_dir: Path, *, live: bool, name: str | None = None, group: str | None = None
) -> MetricSink:
    """`sink`, teed into a W&B run when `live` (`--wandb`)."""
    if not live:
        return sink
    check_installed()
    from harness.tensorboard import TeeSink

    return TeeSink(sink, WandbSink(run_dir, name=name, group=group))
