"""Multiwalker-2x4: PettingZoo's SISL multiwalker with two walkers, as a task with a name of its own.

`env=pettingzoo env.factory=...` runs any PettingZoo ParallelEnv, but every such run is the scenario
`pettingzoo`, so two different envs would share cell ids' scenario part, a report's task and a reference
score. Registering the env as a named task gives it its own name everywhere; its config group (beside
this file) sets the factory and its keyword arguments, so a run names nothing but the task:

    MADPO_PLUGINS=examples/pettingzoo_task/multiwalker.py madpo train env=Multiwalker-2x4 budget=smoke
"""

from __future__ import annotations

from pathlib import Path

from madpo import plugins
from madpo.envs.catalog import pettingzoo_task  # loads no env code: listing names stays fast

# conf/env/Multiwalker-2x4.yaml: env.factory, env.kwargs and the rollout shape of the task.
plugins.add_config_dir(Path(__file__).with_name("conf"))

pettingzoo_task("Multiwalker-2x4")
