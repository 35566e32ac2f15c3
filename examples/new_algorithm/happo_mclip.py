"""HAPPO with a clipped factor (`algo=happo_mclip`): a new algorithm added from outside the package.

HAPPO (madpo/algos/happo.py) weights agent i_m's advantage by M, the joint ratio pibar / pi_old of the
agents updated before it this iteration (Kuba et al., 2022, Eq. 2). M is a product over agents, so with
many agents a few samples can get weights far from 1 and dominate the surrogate. This variant clips M to
[1 - factor_clip, 1 + factor_clip] before weighting, the way PPO clips an agent's own ratio; everything
else (agent orders, PPO epochs, the critic) is HAPPO's. With factor_clip near 0 it is MAPPO-like
per-agent PPO in a sequence; large enough, HAPPO itself.

    MADPO_PLUGINS=examples/new_algorithm/happo_mclip.py madpo train algo=happo_mclip budget=smoke
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from torch import Tensor

from madpo import plugins
from madpo.algos.base import register
from madpo.algos.sequential import AgentObjective, Preceding, Sequential
from madpo.algos.settings import ORDERS, AlgoSettings, bounded, one_of, settings
from madpo.checks import NONNEGATIVE, OPEN_UNIT
from madpo.data import Batch

# conf/algo/happo_mclip.yaml beside this file: `algo=happo_mclip` composes it like a built-in algorithm.
plugins.add_config_dir(Path(__file__).with_name("conf"))


@settings
@dataclass(frozen=True)
class HAPPOClippedFactorSettings(AlgoSettings):
    """The keys of conf/algo/happo_mclip.yaml and what each admits (checked when a config is composed)."""

    name = "happo_mclip"
    order: str = one_of(*ORDERS)
    entropy_coef: float = bounded(NONNEGATIVE)
    factor_clip: float = bounded(OPEN_UNIT)  # in (0, 1)


@register
class HAPPOClippedFactor(Sequential):
    name = "happo_mclip"

    def agent_objective(
        self, batch: Batch, advantages: Tensor, position: int, agent: int, preceding: Preceding
    ) -> AgentObjective:
        eps = float(self.cfg.algo.factor_clip)
        factor = preceding.factor.clamp(1.0 - eps, 1.0 + eps)
        return AgentObjective(factor * advantages, factor)  # the clipped factor is the one logged
