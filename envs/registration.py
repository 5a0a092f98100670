"""Gymnasium ids for every maze, registered when ``envs`` is imported.

=============================  ==============================================
id                             map
=============================  ==============================================
``perdpp/Maze-Map1-v1``        paper Map 1 (random, dense): ``map1-v1``
``perdpp/Maze-Map2-v1``        paper Map 2 (random, sparse): ``map2-v1``
``perdpp/Maze-Map3-v1``        paper Map 3 (lower-left trap): ``map3-v1``
``perdpp/Maze-Map{1,2,3}-v0``  the first reconstruction, ``map1-v0`` ..
``perdpp/Maze-v0``             ``map=`` anything :func:`envs.load_map` accepts
``perdpp/Maze-<Family>-v0``    a generated family member, e.g.
                               ``perdpp/Maze-Sparse16-v0``; ``maze_seed=`` picks
                               the member (default: the family's first
                               evaluation seed)
=============================  ==============================================

Every id has a ``vector_entry_point``, so ``gymnasium.make_vec(id, num_envs=N,
vectorization_mode="vector_entry_point")`` returns a :class:`envs.MazeVectorEnv`.
Every spec carries ``max_episode_steps=100``: ``gymnasium.make`` applies it with
``TimeLimit`` and ``gymnasium.make(id, max_episode_steps=N)`` overrides it;
``make_vec`` (which adds no ``TimeLimit`` to a native vector env) passes the
spec's limit, or a ``max_episode_steps=`` keyword, to :class:`MazeVectorEnv`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from perdpp.envs.catalog import FAMILIES, PAPER_MAP_VERSIONS, PAPER_MAPS
from perdpp.envs.maze_env import MAX_EPISODE_STEPS, MazeEnv
from perdpp.envs.vector_env import MazeVectorEnv

NAMESPACE = "perdpp"
GENERIC_ID = f"{NAMESPACE}/Maze-v0"

_ENTRY = "perdpp.envs.maze_env:MazeEnv"
_VECTOR_ENTRY = "perdpp.envs.vector_env:MazeVectorEnv"


def _family_map(family: str, maze_seed: int | None) -> str:
    fam = FAMILIES[family]
    seed = fam.eval_seeds[0] if maze_seed is None else int(maze_seed)
    return f"{fam.name}@{seed}"


def make_family_env(family: str, maze_seed: int | None = None, **kwargs: Any) -> MazeEnv:
    """A :class:`MazeEnv` on ``family@maze_seed`` (default: the first evaluation seed)."""
    return MazeEnv(map=_family_map(family, maze_seed), **kwargs)


def make_family_vector_env(num_envs: int, family: str, maze_seed: int | None = None, **kwargs: Any) -> MazeVectorEnv:
    """A :class:`MazeVectorEnv` on ``family@maze_seed`` (default: the first evaluation seed)."""
    return MazeVectorEnv(num_envs, map=_family_map(family, maze_seed), **kwargs)


def env_specs() -> dict[str, dict[str, Any]]:
    """id -> ``gymnasium.register`` keyword arguments, for every maze id."""
    specs: dict[str, dict[str, Any]] = {}
    for version in PAPER_MAP_VERSIONS:
        for name in PAPER_MAPS:
            specs[f"{NAMESPACE}/Maze-{name.capitalize()}-{version}"] = {
                "entry_point": _ENTRY,
                "vector_entry_point": _VECTOR_ENTRY,
                "kwargs": {"map": f"{name}-{version}"},
                "max_episode_steps": MAX_EPISODE_STEPS,
            }
    specs[GENERIC_ID] = {
        "entry_point": _ENTRY,
        "vector_entry_point": _VECTOR_ENTRY,
        "kwargs": {"map": "map1"},
        "max_episode_steps": MAX_EPISODE_STEPS,
    }
    for fam in FAMILIES.values():
        specs[fam.env_id] = {
            "entry_point": "perdpp.envs.registration:make_family_env",
            "vector_entry_point": "perdpp.envs.registration:make_family_vector_env",
            "kwargs": {"family": fam.name},
            "max_episode_steps": MAX_EPISODE_STEPS,
        }
    return specs


def env_ids() -> tuple[str, ...]:
    """Every maze id this package registers."""
    return tuple(env_specs())


def register_envs() -> None:
    """Register every id with Gymnasium; ids already registered are left alone (reimport-safe)."""
    for env_id, kwargs in env_specs().items():
        if env_id not in gym.registry:
            gym.register(id=env_id, **kwargs)
