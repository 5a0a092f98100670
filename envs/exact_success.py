"""Exact success probability of a cell-based policy: probability mass propagated over cells.

A policy that picks its action from the agent's cell alone (a myopic rule, or
an epsilon-greedy version of a fixed greedy policy) turns the maze into a
Markov chain on cells plus two absorbing states, *success* (the goal was
reached) and *failure* (an obstacle was hit). Pushing the start's unit mass
through that chain for ``steps`` moves gives the exact probability of reaching
the goal within ``steps`` moves: no sampling, no noise.

:func:`transitions` is the env's rule (:mod:`envs.dynamics`) tabulated: every
(cell, action) pair's next state and reward.
"""

from __future__ import annotations

import numpy as np

from perdpp.envs.dynamics import ACTIONS, Rewards
from perdpp.envs.maze_map import MazeMap

#: Episode length the paper's protocol truncates at (the env's default).
DEFAULT_STEPS = 100


def success_index(maze: MazeMap) -> int:
    """The absorbing *success* state's index in :func:`transitions` (``H * W``)."""
    return maze.height * maze.width


def failure_index(maze: MazeMap) -> int:
    """The absorbing *failure* state's index in :func:`transitions` (``H * W + 1``)."""
    return maze.height * maze.width + 1


def transitions(maze: MazeMap, rewards: Rewards | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The env's rule for every cell and action.

    Returns:
        ``nxt`` int64 [H * W, 8]: the state after taking action ``a`` in cell
        ``r * W + c``: a cell index (the same cell for a move off the grid),
        :func:`success_index` for the goal, :func:`failure_index` for an
        obstacle; and ``reward`` float64 [H * W, 8] (eq. 3.2: goal, obstacle,
        stationary, closer when the squared Euclidean distance to the goal
        strictly drops, farther otherwise; or the potential-based form when
        ``rewards.shaping > 0``, as :func:`envs.dynamics.step_batch` computes
        it). Rows of obstacle cells and of the goal are filled but never
        reached. O(H * W).
    """
    rw = rewards or Rewards()
    height, width = maze.height, maze.width
    n = height * width
    rows, cols = np.divmod(np.arange(n, dtype=np.int64), width)
    gr, gc = maze.goal
    here = (gr - rows) ** 2 + (gc - cols) ** 2
    nxt = np.empty((n, 8), dtype=np.int64)
    reward = np.empty((n, 8), dtype=np.float64)
    for a, (dr, dc) in enumerate(ACTIONS.tolist()):
        r, c = rows + dr, cols + dc
        inside = (r >= 0) & (r < height) & (c >= 0) & (c < width)
        rr, cc = np.where(inside, r, 0), np.where(inside, c, 0)
        blocked = inside & maze.grid[rr, cc]
        goal = inside & (rr == gr) & (cc == gc)
        closer = ((gr - rr) ** 2 + (gc - cc) ** 2) < here
        nxt[:, a] = np.where(~inside, np.arange(n), np.where(blocked, n + 1, np.where(goal, n, rr * width + cc)))
        move = 0.0 if rw.shaping > 0 else np.where(closer, rw.closer, rw.farther)
        reward[:, a] = np.where(
            ~inside,
            rw.stationary,
            np.where(blocked, rw.obstacle, np.where(goal, rw.goal, move)),
        )
        if rw.shaping > 0:  # envs.dynamics: F = gamma_s * phi(s') - phi(s), phi = 0 after termination
            there = np.where(~inside, here, (gr - rr) ** 2 + (gc - cc) ** 2)
            ended = blocked | goal
            reward[:, a] += rw.shaping * (np.sqrt(here) - np.where(ended, 0.0, rw.shaping_gamma * np.sqrt(there)))
    return nxt, reward


def success_probability(
    maze: MazeMap,
    probs: np.ndarray,
    steps: int = DEFAULT_STEPS,
    start: tuple[int, int] | None = None,
    nxt: np.ndarray | None = None,
) -> float:
    """Probability that the cell policy ``probs`` reaches the goal from ``start`` within ``steps`` moves.

    Args:
        maze: the map.
        probs: float64 [H * W, 8], each row the action distribution in that cell
            (rows sum to 1; rows of obstacle cells are ignored).
        steps: moves before the episode is cut off (the env's truncation).
        start: (row, col); defaults to ``maze.start``.
        nxt: :func:`transitions`' first table, if already computed.

    O(steps * H * W * 8).
    """
    if nxt is None:
        nxt, _ = transitions(maze)
    n = maze.height * maze.width
    start = maze.start if start is None else start
    mass = np.zeros(n + 2, dtype=np.float64)
    mass[start[0] * maze.width + start[1]] = 1.0
    flat_next = nxt.ravel()
    for _ in range(int(steps)):
        moved = np.bincount(flat_next, weights=(mass[:n, None] * probs).ravel(), minlength=n + 2)
        moved[n:] += mass[n:]  # absorbed mass stays absorbed
        mass = moved
    return float(mass[n])


def epsilon_mix(greedy: np.ndarray, epsilon: float) -> np.ndarray:
    """``(1 - epsilon) * greedy + epsilon / 8``: a random action with probability ``epsilon``.

    ``greedy`` float64 [N, 8], rows summing to 1 (a one-hot row for a
    deterministic choice, a uniform row over a tie set).
    """
    return (1.0 - float(epsilon)) * greedy + float(epsilon) / 8.0
