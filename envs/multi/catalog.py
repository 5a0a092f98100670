"""Named multi-agent maps and how a map spec becomes a :class:`MultiMap`.

``load_multi_map(spec, k, placement_seed)`` accepts, in this order:

* a :class:`MultiMap` (its first k agents) or a :class:`envs.MazeMap` (k agents placed on it);
* a multi-agent map name: ``"multi_cross"``, ``"multi_pair"`` (files
  ``envs/maps/multi_<name>.txt`` in the letters format);
* a path to a map file: a letters map gives its agents, a single-agent map gets
  k placed agents;
* anything :func:`envs.load_map` accepts (``"map1"``, ``"sparse16@3"``): k
  agents placed on that single-agent map.

On a letters map, ``k=None`` takes every agent of the map and a smaller k its
first k letters. On a single-agent map, ``k=None`` means 3, and starts and goals
are drawn by :func:`envs.multi.placement.place_agents` with
``np.random.default_rng(placement_seed)``; the result is named
``<map>+k<k>@<placement_seed>``.

==================  =======  ======  ================================================
name                size     agents  what it tests
==================  =======  ======  ================================================
``multi_pair``      6x6      2       two agents whose straight paths cross in the middle
``multi_cross``     9x9      3       three agents through one central room with 4 doors
==================  =======  ======  ================================================
"""

from __future__ import annotations

import functools
import os
from importlib import resources
from pathlib import Path

import numpy as np

from perdpp.envs.catalog import load_map
from perdpp.envs.maze_map import MazeMap, parse_map
from perdpp.envs.multi.multi_map import MultiMap, is_letters_map, parse_multi_map
from perdpp.envs.multi.placement import check_agent_count, place_agents

MULTI_MAPS: tuple[str, ...] = ("multi_pair", "multi_cross")
DEFAULT_AGENTS = 3


@functools.cache
def _named(name: str) -> MultiMap:
    text = resources.files("perdpp.envs").joinpath("maps", f"{name}.txt").read_text(encoding="utf-8")
    return parse_multi_map(text, source=f"envs/maps/{name}.txt", name=name)


def multi_maps() -> tuple[str, ...]:
    """Names of the built-in multi-agent maps."""
    return MULTI_MAPS


def _from_single(maze: MazeMap, k: int | None, placement_seed: int) -> MultiMap:
    if isinstance(placement_seed, bool) or not isinstance(placement_seed, (int, np.integer)) or placement_seed < 0:
        raise ValueError(f"placement_seed must be a non-negative integer, got {placement_seed!r}")
    placed = place_agents(maze, DEFAULT_AGENTS if k is None else k, np.random.default_rng(int(placement_seed)))
    return MultiMap(
        name=f"{placed.name}@{int(placement_seed)}",
        grid=placed.grid,
        starts=placed.starts,
        goals=placed.goals,
        labels=placed.labels,
        source=placed.source,
        placement_seed=int(placement_seed),
    )


def _take(maze: MultiMap, k: int | None) -> MultiMap:
    if k is None:
        return maze
    return maze.first(check_agent_count(k, maze.num_agents, f"map {maze.name!r} ({maze.num_agents} letter pairs)"))


def load_multi_map(
    spec: str | os.PathLike[str] | MultiMap | MazeMap, k: int | None = None, placement_seed: int = 0
) -> MultiMap:
    """A :class:`MultiMap` from a name, a path or a map object (rules in the module docstring).

    Raises:
        ValueError: an unknown name or missing file (the message lists the valid
            forms), a bad map, or a bad agent count (below 1, or more than the
            map's letters or free cells allow).
    """
    if isinstance(spec, MultiMap):
        return _take(spec, k)
    if isinstance(spec, MazeMap):
        return _from_single(spec, k, placement_seed)
    text_spec = os.fspath(spec)
    if not isinstance(spec, os.PathLike) and text_spec in MULTI_MAPS:
        return _take(_named(text_spec), k)
    path = Path(text_spec)
    if path.is_file():
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"{text_spec}: cannot read map file ({exc.__class__.__name__}: {exc})") from None
        if is_letters_map(text):
            return _take(parse_multi_map(text, source=text_spec, name=path.stem), k)
        return _from_single(parse_map(text, source=text_spec, name=path.stem), k, placement_seed)
    try:
        maze = load_map(text_spec)
    except ValueError as exc:
        raise ValueError(f"{exc}; or a multi-agent map ({', '.join(MULTI_MAPS)})") from None
    return _from_single(maze, k, placement_seed)
