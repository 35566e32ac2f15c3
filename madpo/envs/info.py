"""What every known scenario looks like (agents, dims per observation mode) and whether it runs here."""

from __future__ import annotations

import functools
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from madpo.envs.catalog import OBS_MODES, all_scenarios, family_of

# Every built-in scenario's dims at the default depth, as scenario_info builds them: `madpo envs` reads this
# instead of building every scenario (seconds), and builds any scenario it lacks (a plugin's). A cache, not a
# registration: tests/test_envs.py checks it against the live build; remake it with
# `python -m madpo.envs.info --write` when a scenario or gymnasium-robotics changes.
DIMS_FILE = Path(__file__).with_name("scenario_dims.json")
DEFAULT_AGENT_OBSK = 1


@dataclass(frozen=True)
class ScenarioInfo:
    """One row of `madpo envs`; the dims are None for scenarios that cannot be built on this machine."""

    name: str
    suite: str
    runnable: bool
    n_agents: int | None = None
    act_dims: tuple[int, ...] | None = None
    obs_dims: dict[str, tuple[int, ...]] | None = None  # obs mode -> per-agent observation sizes
    state_dim: int | None = None
    note: str = ""


@functools.cache
def scenario_info(name: str, agent_obsk: int = 1) -> ScenarioInfo:
    """Dims of `name` in every observation mode (local ones at neighbourhood depth `agent_obsk`)."""
    family = family_of(name)  # unknown names raise the catalog's one-line message
    if not family.runnable or family.configured:  # a configured family's dims are its config's env's
        return ScenarioInfo(name, family.suite, family.runnable, note=family.note)
    from madpo.envs import make_vec_env  # MuJoCo and torch: only when dims are built

    obs_dims = {}
    for mode in OBS_MODES:
        venv = make_vec_env(name, n_envs=1, obs_mode=mode, agent_obsk=agent_obsk)
        obs_dims[mode] = tuple(int(d) for d in venv.obs_dims)
        venv.close()
    return ScenarioInfo(
        name=name,
        suite=family.suite,
        runnable=True,
        n_agents=int(venv.n_agents),
        act_dims=tuple(int(d) for d in venv.act_dims),
        obs_dims=obs_dims,
        state_dim=int(venv.state_dim),
    )


def scenario_table(agent_obsk: int = DEFAULT_AGENT_OBSK) -> list[ScenarioInfo]:
    """Every scenario's row: read from DIMS_FILE at the default depth, built at any other."""
    if agent_obsk != DEFAULT_AGENT_OBSK:
        return [scenario_info(name, agent_obsk) for name in all_scenarios()]
    rows = json.loads(DIMS_FILE.read_text())
    return [
        _from_json(rows[name]) if name in rows else scenario_info(name, agent_obsk)
        for name in all_scenarios()
    ]


def _from_json(row: dict) -> ScenarioInfo:
    """A DIMS_FILE row back into the ScenarioInfo it was written from (JSON has lists, not tuples)."""
    act, obs = row["act_dims"], row["obs_dims"]
    return ScenarioInfo(
        **{
            **row,
            "act_dims": None if act is None else tuple(act),
            "obs_dims": None if obs is None else {mode: tuple(dims) for mode, dims in obs.items()},
        }
    )


def write_dims_file(path: Path = DIMS_FILE) -> None:
    rows = {name: asdict(scenario_info(name, DEFAULT_AGENT_OBSK)) for name in all_scenarios()}
    lines = [f"  {json.dumps(name)}: {json.dumps(row)}" for name, row in rows.items()]  # a line a scenario
    path.write_text("{\n" + ",\n".join(lines) + "\n}\n")


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python -m madpo.envs.info --write   (remakes madpo/envs/scenario_dims.json)")
    write_dims_file()
    print(f"wrote {DIMS_FILE}")
