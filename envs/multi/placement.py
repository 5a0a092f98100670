"""Starts and goals for k agents drawn from the free cells of a single-agent map.

Draw rule (deterministic for a given generator state): for agent i = 0..k-1, a
start uniformly among the unused free cells whose connected component still has
at least two unused cells, then a goal uniformly among the other unused cells of
that component. So all 2k cells are distinct and free and each goal is reachable
from its start. Every draw takes two cells from one component, so the draw
succeeds for every k up to ``capacity`` = sum over components of floor(size / 2),
and no further (a larger k is refused up front with a ``ValueError``).
"""

from __future__ import annotations

import functools
import string

import numpy as np

from perdpp.envs.grid_search import UNREACHABLE, bfs_distances
from perdpp.envs.maze_map import MazeMap
from perdpp.envs.multi.multi_map import MultiMap


@functools.lru_cache(maxsize=64)
def _components(maze: MazeMap) -> np.ndarray:
    """int64 [H, W]: component id of each free cell (0, 1, ... in row-major order of first cell), -1 on obstacles."""
    comp = np.full(maze.grid.shape, -1, dtype=np.int64)
    n = 0
    for r, c in np.argwhere(~maze.grid):
        if comp[r, c] < 0:
            comp[bfs_distances(maze.grid, (int(r), int(c))) != UNREACHABLE] = n
            n += 1
    comp.setflags(write=False)
    return comp


def capacity(maze: MazeMap) -> int:
    """The largest k that :func:`place_agents` can place on ``maze``."""
    comp = _components(maze)
    sizes = np.bincount(comp[comp >= 0])
    return int((sizes // 2).sum())


def check_agent_count(k: object, most: int, what: str) -> int:
    """Validate an agent count: an int in 1..``most``; ``what`` names the limit in the message."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
        raise ValueError(f"number of agents must be an integer, got {k!r}")
    if k < 1:
        raise ValueError(f"number of agents must be at least 1, got {k}")
    if k > most:
        raise ValueError(f"{k} agents do not fit: {what} allows at most {most}")
    return int(k)


def place_agents(maze: MazeMap, k: int, rng: np.random.Generator) -> MultiMap:
    """k agents on ``maze``'s grid with starts and goals drawn by the module's rule.

    The map's own ``S`` and ``G`` are ignored (they are ordinary free cells here).
    The result is named ``<map>+k<k>``; the caller may rename it.

    Raises:
        ValueError: k < 1 or k above :func:`capacity` (2k distinct free cells,
            paired within connected components, are needed).
    """
    most = capacity(maze)
    k = check_agent_count(
        k,
        min(most, len(string.ascii_uppercase)),
        f"map {maze.name!r} ({most} start/goal pairs of free cells, 26 letters)",
    )
    comp = _components(maze)
    cells = np.argwhere(comp >= 0)  # row-major: a fixed order to draw from
    cell_comp = comp[cells[:, 0], cells[:, 1]]
    unused = np.ones(len(cells), dtype=bool)
    starts = np.empty((k, 2), dtype=np.int64)
    goals = np.empty((k, 2), dtype=np.int64)
    for i in range(k):
        left = np.bincount(cell_comp[unused], minlength=int(cell_comp.max()) + 1)
        eligible = np.flatnonzero(unused & (left[cell_comp] >= 2))
        s = int(eligible[rng.integers(len(eligible))])
        unused[s] = False
        same = np.flatnonzero(unused & (cell_comp == cell_comp[s]))
        g = int(same[rng.integers(len(same))])
        unused[g] = False
        starts[i], goals[i] = cells[s], cells[g]
    labels = tuple(string.ascii_uppercase[:k])
    return MultiMap(
        name=f"{maze.name}+k{k}", grid=maze.grid, starts=starts, goals=goals, labels=labels, source=maze.source
    )
