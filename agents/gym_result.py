"""The result of one seed's run on a Gymnasium task: a plain dataclass, JSON-able via ``to_dict``."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

#: Training episodes in ``last100_return``: the window CleanRL's benchmark tables and the MinAtar paper score by.
RETURN_WINDOW = 100


@dataclass
class GymRunResult:
    """One seed of one configuration on a Gymnasium task (``env.kind = "gym"``, ``env.map`` the id).

    The metric is the episode return (the env's own reward, summed over an episode;
    ``agent.reward_scale`` scales stored rewards only). There is no success: the maze's
    success fields do not exist here. ``final_return``: the mean, over the last
    ``train.final_window`` epochs that ended an episode, of each epoch's mean return of the
    training episodes that ended in it (exploration included); None when none did.
    ``last100_return``: the mean return of the run's last ``RETURN_WINDOW`` training episodes
    (all if fewer; None when none ended), CleanRL's and MinAtar's score. ``eval_return`` and
    ``eval_return_std``: mean and standard deviation (ddof 0) of the returns of the
    ``train.eval_episodes`` greedy episodes after training (None when it is 0), the
    rl-baselines3-zoo's score. Greedy fields are one greedy episode per epoch from the seed's
    fixed evaluation reset seed. Times in seconds, for the whole lockstep group (``group_seeds``) as in
    :class:`agents.RunResult`.

    The per-epoch ``curve`` has the loop's fields (``agents.loop``) with ``success_rate``,
    ``greedy_success``, ``greedy_turns``, ``greedy_cycle`` and ``start_cells`` None,
    ``mean_return`` None in an epoch that ended no episode, and ``greedy_return`` /
    ``greedy_length`` (that epoch's greedy episode).
    """

    agent: str
    sampler: str
    map: str  # the Gymnasium id (env.map)
    map_digest: str  # envs.gym_spec.GymTask.digest: the id's registration and spaces
    seed: int
    config: dict[str, object]
    config_hash: str
    final_return: float | None  # see the class docstring
    final_episodes: int  # training episodes that ended in those last train.final_window epochs
    episodes: int  # training episodes that ended over the run
    greedy_return: float  # the greedy episode after the last epoch
    greedy_length: int  # its env steps
    best_greedy_return: float  # the highest end-of-epoch greedy return
    best_epoch: int  # the first epoch (1-based) that reached it
    max_episode_steps: int | None  # the registration's time limit (None: a MinAtar id, whose games all end)
    obs_dim: int
    n_actions: int
    env_steps: int
    updates: int
    wall_s: float
    steps_per_s: float
    timing: dict[str, float]
    d_hist: list[int]  # stored transitions by length: d_hist[i] counts steps == i + 1
    curve: list[dict[str, Any]]
    group_seeds: list[int] = field(default_factory=list)
    last100_return: float | None = None  # see the class docstring
    eval_return: float | None = None
    eval_return_std: float | None = None
    eval_episodes: int = 0

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict of every field."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GymRunResult:
        """Inverse of ``to_dict`` (unknown keys are ignored, for forward compatibility)."""
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})
