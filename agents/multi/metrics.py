"""Joint metrics of the multi-agent maze: per-agent success, conflicts and obstacle hits per joint episode."""

from __future__ import annotations

from typing import Any

import numpy as np


class JointLog:
    """Per-seed accumulators of the running joint episode and epoch (k agents per seed).

    A joint episode succeeds when every agent reached its goal; ``conflicts`` counts
    moves another agent blocked, ``obstacle hits`` moves into an obstacle. Epoch fields
    are per completed joint episode of the epoch.
    """

    def __init__(self, num_seeds: int, k: int) -> None:
        self.k = k
        self.run_conflicts = np.zeros(num_seeds, np.int64)
        self.run_hits = np.zeros(num_seeds, np.int64)
        self.run_success = np.zeros((num_seeds, k), bool)
        self.agent_wins = np.zeros(num_seeds, np.int64)
        self.conflict_sum = np.zeros(num_seeds, np.int64)
        self.hit_sum = np.zeros(num_seeds, np.int64)
        self.agent_steps = np.zeros(num_seeds, np.int64)  # agent moves over the run (done agents do not move)

    def moved(self, s: int, i: int, info: dict[str, Any]) -> None:
        """Agent i of seed slot s made a move with this ``info``."""
        self.run_conflicts[s] += info["blocked"]
        self.run_hits[s] += info["collision"]
        self.run_success[s, i] = info["success"]

    def episode_ended(self, s: int) -> bool:
        """Seed slot s's joint episode ended: fold it into the epoch; returns its joint success."""
        joint = bool(self.run_success[s].all())
        self.agent_wins[s] += int(self.run_success[s].sum())
        self.conflict_sum[s] += self.run_conflicts[s]
        self.hit_sum[s] += self.run_hits[s]
        self.run_conflicts[s] = self.run_hits[s] = 0
        self.run_success[s] = False
        return joint

    def close(self, episodes: np.ndarray) -> list[dict[str, Any]]:
        """The epoch's rows per seed, given its completed joint ``episodes [S]``; resets the epoch sums."""
        rows = []
        for i, e in enumerate(int(x) for x in episodes):
            rows.append(
                {
                    "agent_success_rate": float(self.agent_wins[i] / (e * self.k)) if e else 0.0,
                    "conflicts_per_episode": float(self.conflict_sum[i] / e) if e else 0.0,
                    "obstacle_hits_per_episode": float(self.hit_sum[i] / e) if e else 0.0,
                }
            )
        self.agent_wins[:] = 0
        self.conflict_sum[:] = self.hit_sum[:] = 0
        return rows
