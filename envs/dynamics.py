"""The maze's transition, reward and observation: one kernel for every env.

Both :class:`envs.MazeEnv` (with a batch of one) and :class:`envs.MazeVectorEnv`
call :func:`step_batch`, so the single and the vector env cannot disagree on a
transition. Observations depend only on the cell, so :func:`observation_table`
computes them once per map and the kernel copies a row: a step costs a few
nanoseconds per env.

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

With ``Rewards.shaping = k > 0`` the reward is potential-based instead (Ng, Harada and
Russell, 1999): rule 5's move earns 0 in place of ``closer``/``farther``, and every
step adds ``F = gamma_s * phi(s') - phi(s)`` with ``phi(s) = -k * dist(s, goal)``
(Euclidean) and ``phi = 0`` once the episode has terminated; ``gamma_s`` is
``Rewards.shaping_gamma``, the learner's discount. Around any cycle the discounted sum
of F telescopes to what the start's potential fixes, so no loop earns from shaping and
the optimal policies are those of the goal, obstacle and stationary rewards alone.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass

import numba
import numpy as np

from perdpp.envs.grid_search import MOVES

#: (drow, dcol) of the 8 actions in the paper's order: 0 front (up), 1 back
#: (down), 2 left, 3 right, 4 left-front, 5 left-back, 6 right-front,
#: 7 right-back. int64 [8, 2], read-only.
ACTIONS = np.array(MOVES, dtype=np.int64)
ACTIONS.setflags(write=False)

ACTION_NAMES: tuple[str, ...] = (
    "front",
    "back",
    "left",
    "right",
    "left-front",
    "left-back",
    "right-front",
    "right-back",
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
    shaping: float = 0.0
    shaping_gamma: float = 0.9

    def __post_init__(self) -> None:
        if self.shaping < 0:
            raise ValueError(f"rewards.shaping must be >= 0 (0 = the paper's closer/farther), got {self.shaping!r}")
        if not 0.0 <= self.shaping_gamma <= 1.0:
            raise ValueError(f"rewards.shaping_gamma must be in [0, 1], got {self.shaping_gamma!r}")

    def as_array(self) -> np.ndarray:
        """float64 [7] in field order, the layout :func:`step_batch` expects."""
        return np.array(astuple(self), dtype=np.float64)


_R_OBSTACLE, _R_STATIONARY, _R_FARTHER, _R_CLOSER, _R_GOAL, _R_SHAPING, _R_SHAPING_GAMMA = range(7)


def observation_table(grid: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """The observation of every cell: float32 [H * W, 10], row ``r * W + c``.

    Columns: ``dx = (goal_col - col) / (W - 1)``, ``dy = (goal_row - row) / (H - 1)``,
    then 8 bits in action order, 1.0 where that neighbour is an obstacle or
    outside the grid. Rows of obstacle cells are filled too and never used.
    Read-only. O(H * W).
    """
    grid = np.asarray(grid, dtype=bool)
    height, width = grid.shape
    # A border of obstacles makes "outside the grid" and "obstacle" one lookup.
    padded = np.ones((height + 2, width + 2), dtype=bool)
    padded[1:-1, 1:-1] = grid
    rows, cols = np.divmod(np.arange(height * width, dtype=np.int64), width)
    table = np.empty((height * width, OBS_SIZE), dtype=np.float32)
    table[:, 0] = (goal[1] - cols) / (width - 1)
    table[:, 1] = (goal[0] - rows) / (height - 1)
    for a, (dr, dc) in enumerate(MOVES):
        table[:, 2 + a] = padded[rows + 1 + dr, cols + 1 + dc]
    table.setflags(write=False)
    return table


def observe(table: np.ndarray, width: int, positions: np.ndarray) -> np.ndarray:
    """Observations of ``positions`` (int64 [N, 2]) from a table: float32 [N, 10], a new array."""
    return table[positions[:, 0] * width + positions[:, 1]]


@numba.njit(cache=True, nogil=True)
def actions_valid(actions):  # pragma: no cover - numba
    """True if every entry of ``actions`` (int64 [N]) is in 0..7."""
    for i in range(actions.shape[0]):
        if actions[i] < 0 or actions[i] > 7:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def step_batch(
    grid,
    table,
    goal,
    rewards,
    max_steps,
    actions,
    skip,
    positions,
    steps,
    obs,
    reward,
    terminated,
    truncated,
    success,
    collision,
    ended,
):  # pragma: no cover - numba
    """Advance N envs by one action each (the rule in the module docstring).

    O(N). In place: ``positions`` int64 [N, 2] and ``steps`` int64 [N] are
    updated; ``obs`` float32 [N, 10], ``reward`` float64 [N] and the bool [N]
    flags ``terminated``, ``truncated``, ``success``, ``collision`` and
    ``ended`` (terminated or truncated) are written.
    ``grid`` bool [H, W]; ``table`` float32 [H * W, 10] from
    :func:`observation_table`; ``goal`` int64 [2]; ``rewards`` float64 [5]
    from :meth:`Rewards.as_array`; ``actions`` int64 [N].
    ``skip`` bool [N]: envs that do not move this call (just autoreset in
    Gymnasium's next-step mode): reward 0, all flags False, steps unchanged,
    obs of their current position. ``skip`` may be the same array as ``ended``
    (each entry is read before it is written).

    Returns the number of envs that ended, or -1, with nothing written, if an
    action is outside 0..7.
    """
    n = actions.shape[0]
    for i in range(n):
        if actions[i] < 0 or actions[i] > 7:
            return -1
    height, width = grid.shape
    goal_r = goal[0]
    goal_c = goal[1]
    n_ended = 0
    for i in range(n):
        if skip[i]:
            reward[i] = 0.0
            terminated[i] = False
            truncated[i] = False
            success[i] = False
            collision[i] = False
            ended[i] = False
            k = positions[i, 0] * width + positions[i, 1]
            for j in range(10):
                obs[i, j] = table[k, j]
            continue
        row = positions[i, 0]
        col = positions[i, 1]
        a = actions[i]
        r = row + _MOVES[a, 0]
        c = col + _MOVES[a, 1]
        steps[i] += 1
        hit = False
        reached = False
        # Squared integer distances: exact, no float ties.
        before = (goal_r - row) ** 2 + (goal_c - col) ** 2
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
            after = (goal_r - r) ** 2 + (goal_c - c) ** 2
            if rewards[_R_SHAPING] > 0.0:
                reward[i] = 0.0
            else:
                reward[i] = rewards[_R_CLOSER] if after < before else rewards[_R_FARTHER]
            row = r
            col = c
        if rewards[_R_SHAPING] > 0.0:
            # F = gamma_s * phi(s') - phi(s), phi = -k * distance, phi = 0 after termination.
            shaped = rewards[_R_SHAPING] * np.sqrt(np.float64(before))
            if not (hit or reached):
                now = (goal_r - row) ** 2 + (goal_c - col) ** 2
                shaped -= rewards[_R_SHAPING] * rewards[_R_SHAPING_GAMMA] * np.sqrt(np.float64(now))
            reward[i] += shaped
        positions[i, 0] = row
        positions[i, 1] = col
        done = hit or reached
        trunc = (not done) and steps[i] >= max_steps
        terminated[i] = done
        truncated[i] = trunc
        success[i] = reached
        collision[i] = hit
        ended[i] = done or trunc
        if done or trunc:
            n_ended += 1
        k = row * width + col
        for j in range(10):
            obs[i, j] = table[k, j]
    return n_ended
