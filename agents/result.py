"""The result of one seed's training run: a plain dataclass, JSON-able via ``to_dict``."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any


@dataclass
class RunResult:
    """One seed of one configuration.

    Units: lengths in moves (cells visited - 1), turns as ``envs.count_turns``, success
    rates in [0, 1], returns in the paper's reward units, times in seconds. Timing and
    ``wall_s`` are for the whole lockstep group the seed trained in (``group_seeds``);
    ``steps_per_s`` is this seed's env steps over that wall time, so the group's
    aggregate throughput is the sum over its seeds.
    """

    agent: str  # display name: "pded" for elastic + per_dpp, else the learner
    sampler: str
    map: str
    map_digest: str
    seed: int
    config: dict[str, object]  # flat config (every key)
    config_hash: str
    final_success: float  # mean success rate of the last train.final_window epochs
    convergence_epoch: int  # first epoch (1-based) reaching final_success
    greedy_success: bool  # greedy rollout from the start after the last epoch
    path_length: int | None  # that rollout's moves if it reached the goal
    turns: int | None
    best_path_length: int | None  # shortest successful end-of-epoch greedy rollout
    best_turns: int | None
    best_epoch: int | None
    optimal_length: int  # the oracle's shortest path on this map
    optimal_turns: int
    optimal_path: list[list[int]]  # the oracle's path, start and goal included
    env_steps: int
    updates: int
    wall_s: float
    steps_per_s: float
    final_path: list[list[int]]  # [[row, col], ...] of the last greedy rollout, start included
    best_path: list[list[int]] | None
    timing: dict[str, float]  # env_s, learner_s, sampler_s, clustering_s, other_s (group totals)
    d_hist: list[int]  # stored transitions by length: d_hist[i] counts steps == i + 1 (paper's d+1)
    curve: list[dict[str, Any]]  # one dict per epoch (see the agents.train module docstring)
    group_seeds: list[int] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict of every field."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunResult:
        """Inverse of ``to_dict`` (unknown keys are ignored, for forward compatibility)."""
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})
