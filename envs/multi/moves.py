"""Simultaneous moves: which agents' moves are stopped by other agents.

Each agent on the grid has first been through the single-agent rule
(:mod:`envs.dynamics`), which says where it would end up alone. Those outcomes
fall in three kinds:

- *stay*: the move would leave the grid; the agent keeps its cell;
- *leave*: the destination is an obstacle; the agent is done and leaves the
  grid this step, so its cell is free for others this very step;
- *move*: the destination is a free cell (possibly the agent's goal).

Among the movers, a move is *blocked* (the agent keeps its cell and gets the
stationary penalty instead of its single-agent reward) when:

1. *same target*: two or more movers head for the same cell: all of them;
2. *swap*: two movers head for each other's cells: both;
3. *occupied*: a mover heads for the cell of an agent that keeps it (a stayer,
   or a mover blocked by rules 1-3): the mover. Rule 3 is applied until nothing
   changes, so a block travels back along a chain of agents.

The result is the largest set of moves consistent with these rules: a chain of
moves into cells being vacated goes through, and so does a rotation of three or
more agents around a cycle (every cell of the cycle is being vacated; only the
two-agent cycle, a swap, is forbidden). Only cells are checked, never the segments
between them, as in the single-agent rule where a diagonal move checks only its
destination; so two diagonal moves may cross between four cells.

Cost O(k^2) per pass and at most k passes: k is at most 26.
"""

from __future__ import annotations

import numpy as np

STAY, LEAVE, MOVE = 0, 1, 2


def resolve(positions: np.ndarray, kinds: np.ndarray, dests: np.ndarray) -> np.ndarray:
    """Which moves other agents block.

    Args:
        positions: int64 [n, 2] (row, col) of the n agents on the grid.
        kinds: int [n], each ``STAY``, ``LEAVE`` or ``MOVE`` (the single-agent outcome).
        dests: int64 [n, 2], the destination of each ``MOVE`` (other rows ignored).

    Returns:
        bool [n]: True for a ``MOVE`` that is blocked (rules in the module docstring);
        always False for ``STAY`` and ``LEAVE``.
    """
    n = len(kinds)
    pos = [(int(positions[i, 0]), int(positions[i, 1])) for i in range(n)]
    movers = [i for i in range(n) if kinds[i] == MOVE]
    dest = {i: (int(dests[i, 0]), int(dests[i, 1])) for i in movers}
    blocked = np.zeros(n, dtype=bool)

    heading: dict[tuple[int, int], list[int]] = {}
    for i in movers:
        heading.setdefault(dest[i], []).append(i)
    for group in heading.values():  # rule 1
        if len(group) > 1:
            blocked[group] = True
    occupant = {pos[i]: i for i in range(n)}
    for i in movers:  # rule 2
        j = occupant.get(dest[i])
        if j is not None and kinds[j] == MOVE and dest[j] == pos[i]:
            blocked[i] = blocked[j] = True

    changed = True
    while changed:  # rule 3, to a fixed point
        changed = False
        for i in movers:
            if blocked[i]:
                continue
            j = occupant.get(dest[i])
            if j is not None and (kinds[j] == STAY or blocked[j]):
                blocked[i] = True
                changed = True
    return blocked
