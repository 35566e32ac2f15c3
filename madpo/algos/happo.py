"""HAPPO (Kuba et al., 2022): agents update one after another, in a fresh random order each iteration.

Agent i_m maximises the clipped surrogate of Eq. 1 with M = (prod of the preceding agents' ratios
pibar/pi on the whole batch) x advantage (Eq. 2); the factor starts at 1 and is multiplied by the agent's
new/old ratio right after its update, as in HARL (madpo/algos/sequential.py). The critic is trained
once, after all actors.
"""

from __future__ import annotations

from torch import Tensor

from madpo.algos.base import register
from madpo.algos.sequential import AgentObjective, Preceding, Sequential
from madpo.data import Batch


@register
class HAPPO(Sequential):
    name = "happo"

    def agent_objective(
        self, batch: Batch, advantages: Tensor, position: int, agent: int, preceding: Preceding
    ) -> AgentObjective:
        return AgentObjective(preceding.factor * advantages, preceding.factor)  # Eq. 2: M x advantage
