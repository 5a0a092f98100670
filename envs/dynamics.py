"""The maze's transition, reward and observation: one kernel for every env.

Both :class:`envs.MazeEnv` (with a batch of one) and :class:`envs.MazeVectorEnv`
call :func:`step_batch` and :func:`observe_batch`, so the single and the vector
env cannot disagree on a transition.

Rule, applied to each env of the batch independently (paper, eq. 3.2):

1. ``dest = position + ACTIONS[action]``; ``steps += 1``.
2. ``dest`` outside the grid: the agent stays, reward ``stationary`` (-200).
3. ``dest`` is an obstacle: the agent stays where it was, reward ``obstacle``
   (-500), the episode terminates with ``collision = True``.
4. ``dest`` is the goal: the agent moves there, reward ``goal`` (+500), the
   episode terminates with ``success = True``.
5. otherwise the agent moves; reward ``closer`` (+100) if its Euclidean distance
   to the goal strictly decreased, else ``farther`` (-100).
6. ``truncated = steps >= max_episode_steps and not terminated``.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass

import numba
import numpy as np

from envs.grid_search import MOVES

#: (drow, dcol) of the 8 actions in the paper's order: 0 front (up), 1 back
#: (down), 2 left, 3 right, 4 left-front, 5 left-back, 6 right-front,
#: 7 right-back. int64 [8, 2], read-only.
ACTIONS = np.array(MOVES, dtype=np.int64)
ACTIONS.setflags(write=False)

ACTION_NAMES: tuple[str, ...] = (
    "front", "back", "left", "right", "left-front", "left-back", "right-front", "right-back",
)

OBS_SIZE = 10

_MOVES = ACTIONS  # a module-level global array: numba freezes it as a constant


@dataclass(frozen=True)
class Rewards:
    """Reward per outcome of a step (paper, eq. 3.2; the defaults are the paper's).

    Attributes:
        obstacle: moving into an obstacle (the episode terminates, failure).
        stationary: a move off the grid, which leaves the agent in place.
        farther: a move that does not decrease the Euclidean distance to the goal.
        closer: a move that strictly decreases the Euclidean distance to the goal.
        goal: reaching the goal (the episode terminates, success).
    """

    obstacle: float = -500.0
    stationary: float = -200.0
    farther: float = -100.0
    closer: float = 100.0
    goal: float = 500.0

    def as_array(self) -> np.ndarray:
        """float64 [5] in field order, the layout :func:`step_batch` expects."""
        return np.array(astuple(self), dtype=np.float64)


_R_OBSTACLE, _R_STATIONARY, _R_FARTHER, _R_CLOSER, _R_GOAL = range(5)


@numba.njit(cache=True, nogil=True)
def _observe_one(grid, goal_r, goal_c, row, col, obs, i):  # pragma: no cover - numba
    height, width = grid.shape
    obs[i, 0] = (goal_c - col) / (width - 1)
    obs[i, 1] = (goal_r - row) / (height - 1)
    for a in range(8):
        r = row + _MOVES[a, 0]
        c = col + _MOVES[a, 1]
        blocked = r < 0 or r >= height or c < 0 or c >= width or grid[r, c]
        obs[i, 2 + a] = 1.0 if blocked else 0.0


@numba.njit(cache=True, nogil=True)
def observe_batch(grid, goal, positions, obs):  # pragma: no cover - numba
    """Write the observation of each position into ``obs``.

    Args:
        grid: bool [H, W], True = obstacle.
        goal: int64 [2] (row, col).
        positions: int64 [N, 2] (row, col).
        obs: float32 [N, 10], written: dx, dy, then 8 obstacle-or-outside bits.
    """
    for i in range(positions.shape[0]):
        _observe_one(grid, goal[0], goal[1], positions[i, 0], positions[i, 1], obs, i)


@numba.njit(cache=True, nogil=True)
def step_batch(
    grid, goal, rewards, max_steps, actions, skip, positions, steps,
    obs, reward, terminated, truncated, success, collision,
):  # pragma: no cover - numba
    """Advance N envs by one action each (the rule in the module docstring).

    O(N). In place: ``positions`` int64 [N, 2] and ``steps`` int64 [N] are
    updated; ``obs`` float32 [N, 10], ``reward`` float64 [N] and the bool [N]
    flags ``terminated``, ``truncated``, ``success``, ``collision`` are written.
    ``grid`` bool [H, W]; ``goal`` int64 [2]; ``rewards`` float64 [5] from
    :meth:`Rewards.as_array`; ``actions`` int64 [N] in 0..7 (not checked here).
    ``skip`` bool [N]: envs that do not move this call (just autoreset in
    Gymnasium's next-step mode): reward 0, all flags False, steps unchanged,
    obs of their current position.
    """
    height, width = grid.shape
    goal_r = goal[0]
    goal_c = goal[1]
    for i in range(actions.shape[0]):
        if skip[i]:
            reward[i] = 0.0
            terminated[i] = False
            truncated[i] = False
            success[i] = False
            collision[i] = False
            _observe_one(grid, goal_r, goal_c, positions[i, 0], positions[i, 1], obs, i)
            continue
        row = positions[i, 0]
        col = positions[i, 1]
        a = actions[i]
        r = row + _MOVES[a, 0]
        c = col + _MOVES[a, 1]
        steps[i] += 1
        hit = False
        reached = False
        if r < 0 or r >= height or c < 0 or c >= width:
            reward[i] = rewards[_R_STATIONARY]
        elif grid[r, c]:
            reward[i] = rewards[_R_OBSTACLE]
            hit = True
        elif r == goal_r and c == goal_c:
            reward[i] = rewards[_R_GOAL]
            reached = True
            row = r
            col = c
        else:
            # Squared integer distances: exact, no float ties.
            before = (goal_r - row) ** 2 + (goal_c - col) ** 2
            after = (goal_r - r) ** 2 + (goal_c - c) ** 2
            reward[i] = rewards[_R_CLOSER] if after < before else rewards[_R_FARTHER]
            row = r
            col = c
        positions[i, 0] = row
        positions[i, 1] = col
        terminated[i] = hit or reached
        truncated[i] = (not (hit or reached)) and steps[i] >= max_steps
        success[i] = reached
        collision[i] = hit
        _observe_one(grid, goal_r, goal_c, row, col, obs, i)
