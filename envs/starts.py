"""Where episodes start: the map's start cell, or a uniform draw over valid cells."""

from __future__ import annotations

import functools

import numpy as np

from perdpp.envs.grid_search import bfs_distances
from perdpp.envs.maze_map import MazeMap


@functools.lru_cache(maxsize=256)
def _valid_starts(maze: MazeMap) -> np.ndarray:
    dist = bfs_distances(maze.grid, maze.goal)
    # Any free cell that can reach the goal, the goal itself excluded; the
    # graph is undirected, so "reachable from the goal" is the same set.
    cells = np.argwhere(dist > 0).astype(np.int64)  # row-major order: fixed
    cells.setflags(write=False)
    return cells


def valid_starts(maze: MazeMap) -> np.ndarray:
    """int64 [K, 2] (row, col) of free cells, not the goal, that can reach the goal.

    Row-major order, read-only, cached per map.
    """
    return _valid_starts(maze)


def draw_start(rng: np.random.Generator, cells: np.ndarray) -> tuple[int, int]:
    """One cell of ``cells`` (int64 [K, 2]) drawn uniformly with ``rng``.

    The single and the vector env both call this, one draw per reset, so an env
    seeded alike starts alike in both.
    """
    r, c = cells[int(rng.integers(cells.shape[0]))]
    return int(r), int(c)


def check_start(maze: MazeMap, cell: tuple[int, int]) -> tuple[int, int]:
    """Validate a user-given start cell; returns it as (int, int).

    Raises:
        ValueError: not a pair of integers, outside the grid, an obstacle, the goal, or cut off from the goal.
    """
    if (
        not isinstance(cell, (tuple, list, np.ndarray))
        or len(cell) != 2
        or not all(isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) for v in cell)
    ):
        raise ValueError(f"start must be a (row, col) pair of integers, got {cell!r}")
    r, c = int(cell[0]), int(cell[1])
    if not (0 <= r < maze.height and 0 <= c < maze.width):
        raise ValueError(f"start {(r, c)} is outside the {maze.height}x{maze.width} grid")
    if maze.grid[r, c]:
        raise ValueError(f"start {(r, c)} is an obstacle")
    if (r, c) == maze.goal:
        raise ValueError(f"start {(r, c)} is the goal")
    if bfs_distances(maze.grid, maze.goal)[r, c] < 0:
        raise ValueError(f"goal is unreachable from start {(r, c)}")
    return r, c
