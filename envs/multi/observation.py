"""What each agent sees: the paper's 10 values for itself, an agent channel, its identity.

Layout of one agent's float32 vector, length ``18 + k`` (``obs_size(k)``):

==========  ==========================================================================
index       meaning
==========  ==========================================================================
0           ``dx = (goal_col - col) / (width - 1)``, to this agent's own goal
1           ``dy = (goal_row - row) / (height - 1)``
2..9        blocked bits in action order: 1.0 if that neighbour is an obstacle,
            outside the grid, or holds another agent still on the grid
10..17      agent bits in action order: 1.0 if that neighbour holds another agent
            (so bits 2..9 minus bits 10..17 are the walls)
18..18+k-1  one-hot identity of the agent (agent_i -> index 18 + i), for parameter sharing
==========  ==========================================================================

Indices 0..9 are exactly :class:`envs.MazeEnv`'s observation when no other agent
is adjacent; they come from the single-agent observation table of the agent's
goal (:func:`envs.dynamics.observation_table`).
"""

from __future__ import annotations

import numpy as np

from perdpp.envs.dynamics import ACTIONS, OBS_SIZE

AGENT_BITS = slice(OBS_SIZE, OBS_SIZE + 8)
BLOCKED_BITS = slice(2, 10)
ID_START = OBS_SIZE + 8

# (drow + 1, dcol + 1) -> action index of that neighbour; -1 for the centre.
_DIRECTION = np.full((3, 3), -1, dtype=np.int64)
for _a, (_dr, _dc) in enumerate(ACTIONS):
    _DIRECTION[_dr + 1, _dc + 1] = _a


def obs_size(k: int) -> int:
    """Length of one agent's observation with k agents: 18 + k."""
    return ID_START + k


def observe_agents(
    tables: list[np.ndarray], width: int, positions: np.ndarray, on_grid: np.ndarray, which: list[int], out: np.ndarray
) -> None:
    """Write the observations of agents ``which`` into ``out[which]``.

    Args:
        tables: per agent, float32 [H * W, 10], the single-agent table of its goal.
        width: grid width W.
        positions: int64 [k, 2] (row, col) of every agent.
        on_grid: bool [k], agents still on the grid (the only ones others see).
        which: the agents to observe (may include agents that just left the grid:
            their final observation, at their last cell).
        out: float32 [k, 18 + k], rows ``which`` written.
    """
    others = [j for j in range(len(on_grid)) if on_grid[j]]
    for i in which:
        r, c = int(positions[i, 0]), int(positions[i, 1])
        row = out[i]
        row[:] = 0.0
        row[:OBS_SIZE] = tables[i][r * width + c]
        for j in others:
            if j == i:
                continue
            dr, dc = int(positions[j, 0]) - r, int(positions[j, 1]) - c
            # (0, 0) happens only for an agent that just left by hitting an
            # obstacle: another agent may step into the cell it left.
            if -1 <= dr <= 1 and -1 <= dc <= 1 and (dr or dc):
                a = _DIRECTION[dr + 1, dc + 1]
                row[2 + a] = 1.0
                row[OBS_SIZE + a] = 1.0
        row[ID_START + i] = 1.0
