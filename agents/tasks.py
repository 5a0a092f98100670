"""The task kinds (``env.kind``): one table that every consumer dispatches on.

``TASK_KINDS[kind]`` is a :class:`TaskKind` with a stable API:

- ``result_type``: the dataclass of one seed's result (``to_dict``/``from_dict``);
- ``primary_metric``: the result field a leaderboard ranks by and a tuner maximises;
- ``sections``: the names of the leaderboard sections that show this kind's cells, in page
  order (modules of ``perdpp.bench.leaderboard.sections``);
- ``env``: the task env the loop drives (``agents.task_env.TaskEnv``);
- ``draw_block``: env steps of exploration draws made at once per seed (part of every
  random stream, so fixed per kind);
- ``load_map(cfg)``: the map a configuration trains on (for digests and checks; a Gymnasium
  task's ``envs.gym_spec.GymTask``);
- ``tunable`` (``perdpp tune`` can tune it) and ``heldout_eval`` (held-out maps apply).

``task_kind(cfg)`` looks a configuration's kind up; a kind is one entry here. Every kind
trains through the one loop (``agents.loop.train_group``), which dispatches on this table.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from perdpp.agents.gym_result import GymRunResult
from perdpp.agents.multi.result import MultiRunResult
from perdpp.agents.result import RunResult

if TYPE_CHECKING:
    from perdpp.agents.config import ExperimentConfig
    from perdpp.agents.task_env import TaskEnv


def _maze_env(cfg: ExperimentConfig, num_seeds: int) -> TaskEnv:
    from perdpp.agents.task_env import MazeTask

    return MazeTask(cfg, num_seeds)


def _multi_env(cfg: ExperimentConfig, num_seeds: int) -> TaskEnv:
    from perdpp.agents.multi.env import MultiTask

    return MultiTask(cfg, num_seeds)


def _gym_env(cfg: ExperimentConfig, num_seeds: int) -> TaskEnv:
    from perdpp.agents.gym_task import GymTaskEnv

    return GymTaskEnv(cfg, num_seeds)


def _maze_map(cfg: ExperimentConfig) -> Any:
    from perdpp import envs

    return envs.load_map(cfg.env.map)


def _multi_map(cfg: ExperimentConfig) -> Any:
    from perdpp.agents.multi.env import multi_map_of

    return multi_map_of(cfg)


def _gym_map(cfg: ExperimentConfig) -> Any:
    from perdpp.agents.gym_task import gym_task_of

    return gym_task_of(cfg)


@dataclass(frozen=True)
class TaskKind:
    """One ``env.kind``: see the module docstring."""

    name: str
    result_type: type
    primary_metric: str
    sections: tuple[str, ...]
    env: Callable[[ExperimentConfig, int], TaskEnv]
    draw_block: int
    load_map: Callable[[ExperimentConfig], Any]
    tunable: bool
    heldout_eval: bool


TASK_KINDS: dict[str, TaskKind] = {
    "single": TaskKind(
        name="single",
        result_type=RunResult,
        primary_metric="final_success",
        sections=("vs_paper", "maps", "improvement", "sweep", "aggregate", "elastic", "loops", "heldout", "seeds"),
        env=_maze_env,
        draw_block=1024,
        load_map=_maze_map,
        tunable=True,
        heldout_eval=True,
    ),
    "multi": TaskKind(
        name="multi",
        result_type=MultiRunResult,
        primary_metric="final_joint_success",
        sections=("multi_maps", "multi_seeds"),
        env=_multi_env,
        draw_block=256,
        load_map=_multi_map,
        tunable=False,
        heldout_eval=False,
    ),
    "gym": TaskKind(
        name="gym",
        result_type=GymRunResult,
        primary_metric="final_return",
        sections=("gym_tasks",),
        env=_gym_env,
        draw_block=1024,
        load_map=_gym_map,
        tunable=False,
        heldout_eval=False,
    ),
}


def task_kind(cfg: ExperimentConfig) -> TaskKind:
    """The :class:`TaskKind` of ``cfg.env.kind``."""
    return TASK_KINDS[cfg.env.kind]
