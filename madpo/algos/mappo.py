"""MAPPO (Yu et al., 2022): one actor shared by all agents, updated simultaneously on every agent's samples.

With global observations each agent's input carries its one-hot id, so the shared actor still tells
agents apart (as the paper runs MAPPO: parameter sharing on).
"""

from __future__ import annotations

from madpo.algos.base import Algorithm, Stats, register
from madpo.data import Batch


@register
class MAPPO(Algorithm):
    name = "mappo"
    shares_actor = True

    def update(self, batch: Batch) -> dict[str, float]:
        n_agents, n = batch.old_log_probs.shape
        advantages = self.normalized_advantages(batch).repeat(n_agents)  # joint advantage for every agent
        stats = Stats()
        step = self.update_actor(
            0,
            batch.obs.reshape(n_agents * n, -1),
            batch.actions.reshape(n_agents * n, -1),
            batch.old_log_probs.reshape(-1),
            advantages,
        )
        stats.add(step.stats)
        stats.add(self.update_critic(batch))
        return stats.means()
