"""Breadth-first distances on the 8-connected maze grid.

The move rule is the dynamics' rule: from any cell the agent may step to any of
the 8 neighbours that is inside the grid and free; a diagonal step checks only
its destination cell (no corner cutting test). Because a move's legality depends
only on its destination, and every cell on a path is free, the graph is
undirected: distances *to* a cell equal distances *from* it.
"""

from __future__ import annotations

from collections import deque

import numpy as np

# (drow, dcol) in the paper's action order; envs.dynamics re-exports it as ACTIONS.
MOVES: tuple[tuple[int, int], ...] = (
    (-1, 0),  # 0 front (up)
    (1, 0),  # 1 back (down)
    (0, -1),  # 2 left
    (0, 1),  # 3 right
    (-1, -1),  # 4 left-front
    (1, -1),  # 5 left-back
    (-1, 1),  # 6 right-front
    (1, 1),  # 7 right-back
)

UNREACHABLE = -1


def bfs_distances(grid: np.ndarray, source: tuple[int, int]) -> np.ndarray:
    """Moves needed to reach every cell from ``source``.

    Args:
        grid: bool [H, W], True = obstacle.
        source: (row, col) of a free cell.

    Returns:
        int64 [H, W]: the number of moves from ``source`` to each cell, or
        ``UNREACHABLE`` (-1) for obstacles and cells that cannot be reached.
        O(H * W) time.
    """
    height, width = grid.shape
    # Flat arrays and a plain deque: a 256x256 grid is ~65k cells, well within
    # pure Python, and avoids a numba compile on every fresh interpreter.
    free = (~np.asarray(grid, dtype=bool)).ravel().tolist()
    dist = [UNREACHABLE] * (height * width)
    r0, c0 = source
    start = r0 * width + c0
    if not free[start]:
        raise ValueError(f"source cell {source} is an obstacle")
    dist[start] = 0
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        row, col = divmod(cell, width)
        nd = dist[cell] + 1
        for dr, dc in MOVES:
            r, c = row + dr, col + dc
            if 0 <= r < height and 0 <= c < width:
                nxt = r * width + c
                if free[nxt] and dist[nxt] == UNREACHABLE:
                    dist[nxt] = nd
                    queue.append(nxt)
    return np.asarray(dist, dtype=np.int64).reshape(height, width)
