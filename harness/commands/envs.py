"""`madpo envs`: every scenario the project knows, its agents and dims, and whether it runs here."""

from __future__ import annotations

import textwrap
from typing import TYPE_CHECKING

import typer

from harness.console import echo, fail, fitted_table, styled, terminal_width

if TYPE_CHECKING:
    from madpo.envs.info import ScenarioInfo


def _dims(dims: tuple[int, ...] | None) -> str:
    """One number when every agent has the same size, else the range."""
    if dims is None:
        return "-"
    low, high = min(dims), max(dims)
    return str(low) if low == high else f"{low}-{high}"


def scenarios_table(infos: list[ScenarioInfo], agent_obsk: int, width: int = 80) -> list[str]:
    """One row per scenario; fits `width` by leaving out suite, then state (values are never cut)."""
    header = ["scenario", "agents", "act", "obs", "local", "state", "suite", "runs here"]
    rows = []
    for info in infos:
        obs = info.obs_dims or {}
        rows.append(
            [
                info.name,
                "-" if info.n_agents is None else str(info.n_agents),
                _dims(info.act_dims),
                _dims(obs.get("global")),
                _dims(obs.get("local")),
                "-" if info.state_dim is None else str(info.state_dim),
                info.suite,
                "yes" if info.runnable else f"no: {info.note}",
            ]
        )
    table = fitted_table(header, rows, width, optional=["suite", "state"], right=header[1:6])
    return [styled("Scenarios", "italic"), *table]


def scenarios_caption(agent_obsk: int) -> str:
    return (
        f"Dims per agent (a range where agents differ): act, obs (global observation), local (local "
        f"observation at agent_obsk={agent_obsk}); state: the critic's input. MuJoCo-ShadowHand* are "
        "MuJoCo ports of Bi-DexHands; the ShadowHand* originals need Isaac Gym, which PyPI does not have."
    )


def envs(
    agent_obsk: int = typer.Option(1, "--agent-obsk", help="Neighbourhood depth of local observations."),
) -> None:
    """List every scenario: agents, action and observation dims per mode, state dim, runnable here."""
    if agent_obsk < 0:
        fail(f"--agent-obsk must be >= 0, got {agent_obsk}")
    from madpo.envs.info import scenario_table

    infos = scenario_table(agent_obsk)
    width = terminal_width()
    for line in scenarios_table(infos, agent_obsk, width):
        echo(line)  # a table wider than the terminal runs over, never cut
    echo(textwrap.fill(scenarios_caption(agent_obsk), width))
