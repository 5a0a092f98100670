"""Grid-maze environments of the PER-DPP benchmark: maps, generator, oracle, Gymnasium envs.

Importing this package registers the ``perdpp/Maze-*`` Gymnasium ids
(see :mod:`envs.registration`) and the ``perdpp/MultiMaze-*`` PettingZoo ids
(:mod:`envs.multi`). It imports numpy, numba, gymnasium and pettingzoo only
(matplotlib lazily, for :func:`envs.render.draw_png`).
"""

from __future__ import annotations

from perdpp.envs import render
from perdpp.envs.catalog import FAMILIES, Family, load_map, paper_maps
from perdpp.envs.dynamics import ACTION_NAMES, ACTIONS, OBS_SIZE, Rewards
from perdpp.envs.generator import LAYOUTS, generate
from perdpp.envs.maze_env import MazeEnv
from perdpp.envs.maze_map import MazeMap, parse_map
from perdpp.envs.oracle import RewardOptimal, Solution, count_turns, reward_optimal, solve
from perdpp.envs.paper_families import PAPER_FAMILIES, PaperFamily
from perdpp.envs.registration import env_ids, register_envs
from perdpp.envs.starts import valid_starts
from perdpp.envs.vector_env import MazeVectorEnv

register_envs()

from perdpp.envs import multi  # noqa: E402,F401 - after the single-agent modules it builds on; registers its ids

__all__ = [
    "ACTIONS",
    "ACTION_NAMES",
    "FAMILIES",
    "LAYOUTS",
    "OBS_SIZE",
    "PAPER_FAMILIES",
    "Family",
    "MazeEnv",
    "MazeMap",
    "MazeVectorEnv",
    "PaperFamily",
    "RewardOptimal",
    "Rewards",
    "Solution",
    "count_turns",
    "env_ids",
    "generate",
    "load_map",
    "paper_maps",
    "parse_map",
    "register_envs",
    "reward_optimal",
    "render",
    "solve",
    "valid_starts",
]
