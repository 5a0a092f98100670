"""The shortest-path oracle every reported path is measured against.

Moves are the dynamics' moves (8-connected, a diagonal checks only its
destination, every move costs 1). Among all shortest paths the oracle returns
one with the fewest turns (a turn is a step whose action differs from the
previous step's), and among those the lexicographically smallest action
sequence, so the answer is unique.

Method, exact: BFS distances to the goal give the shortest-path DAG (an edge
u -> v is on a shortest path iff d(v) = d(u) - 1). A DP over (cell, previous
action) states, layer by layer in increasing d, gives T[u, p] = the fewest
turns from u to the goal when the previous action was p. Walking forward from
the start and always taking the smallest action that keeps the optimum yields
the lexicographically smallest optimal action sequence.

The paper's reward (+100 per step that gets closer) pays for longer
staircase paths, so a policy optimal for that reward is generally not this
path. :func:`reward_optimal` is the second reference: value iteration on the
known map with the env's exact reward and termination (no time limit) at a
given discount, the greedy path it gives from the start (or the loop it falls
into: at a high discount, stepping away and back again pays forever), and the
exact success rate of that policy with an exploration rate on. Neither is a
target agents are tested to hit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from perdpp.envs.dynamics import Rewards
from perdpp.envs.exact_success import DEFAULT_STEPS, epsilon_mix, success_probability, transitions
from perdpp.envs.grid_search import MOVES, UNREACHABLE, bfs_distances
from perdpp.envs.maze_map import MazeMap

_INF = np.iinfo(np.int64).max // 4


@dataclass(frozen=True)
class Solution:
    """An optimal path.

    Attributes:
        length: number of moves.
        turns: number of turns (:func:`count_turns` of ``actions``).
        euclidean_length: sum of step lengths in cells (1 or sqrt(2) each).
        path: the cells visited, (row, col), start and goal included
            (``length + 1`` entries).
        actions: the actions taken, ``length`` entries in 0..7.
    """

    length: int
    turns: int
    euclidean_length: float
    path: list[tuple[int, int]]
    actions: list[int]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form (the ``perdpp maze solve --json`` output)."""
        return {
            "length": self.length,
            "turns": self.turns,
            "euclidean_length": self.euclidean_length,
            "path": [[r, c] for r, c in self.path],
        }


def count_turns(actions: Sequence[int]) -> int:
    """Number of i > 0 with ``actions[i] != actions[i - 1]``."""
    return sum(1 for prev, cur in zip(actions, actions[1:]) if cur != prev)


def euclidean_length(actions: Sequence[int]) -> float:
    """Sum of step lengths in cells: 1 for a straight move, sqrt(2) for a diagonal."""
    diagonal = sum(1 for a in actions if MOVES[a][0] != 0 and MOVES[a][1] != 0)
    return (len(actions) - diagonal) + diagonal * math.sqrt(2.0)


def _min_turns_table(grid: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """T[r, c, p]: fewest turns from (r, c) to the goal on shortest paths, previous action p.

    ``dist`` is the BFS distance to the goal (int64 [H, W], -1 unreachable).
    Returns int64 [H, W, 8]; unreachable cells hold a large sentinel.
    """
    height, width = grid.shape
    table = np.full((height, width, 8), _INF, dtype=np.int64)
    goal_cells = np.argwhere(dist == 0)
    table[goal_cells[:, 0], goal_cells[:, 1], :] = 0
    moves = np.array(MOVES, dtype=np.int64)
    for d in range(1, int(dist.max()) + 1):
        rows, cols = np.nonzero(dist == d)
        # cost[k, a]: turns if cell k takes action a and then the best continuation
        # (previous action a at the next cell); inf when a leaves the DAG.
        cost = np.full((rows.size, 8), _INF, dtype=np.int64)
        for a, (dr, dc) in enumerate(moves):
            r, c = rows + dr, cols + dc
            ok = (r >= 0) & (r < height) & (c >= 0) & (c < width)
            idx = np.flatnonzero(ok)
            on_dag = dist[r[idx], c[idx]] == d - 1
            idx = idx[on_dag]
            cost[idx, a] = table[r[idx], c[idx], a]
        best_any = cost.min(axis=1, keepdims=True) + 1  # switch to any action: one turn
        table[rows, cols, :] = np.minimum(cost, best_any)
    return table


def solve(maze: MazeMap, start: tuple[int, int] | None = None) -> Solution:
    """The min-turn, lexicographically smallest shortest path to the goal.

    Args:
        maze: the map.
        start: (row, col) to start from; defaults to ``maze.start``.

    Raises:
        ValueError: the start is outside the grid, an obstacle, or cannot reach
            the goal.

    O(H * W * 8) time and memory.
    """
    start = maze.start if start is None else (int(start[0]), int(start[1]))
    grid = maze.grid
    height, width = grid.shape
    if not (0 <= start[0] < height and 0 <= start[1] < width):
        raise ValueError(f"start {start} is outside the {height}x{width} grid")
    if grid[start]:
        raise ValueError(f"start {start} is an obstacle")
    dist = bfs_distances(grid, maze.goal)
    if dist[start] == UNREACHABLE:
        raise ValueError(f"goal {maze.goal} is unreachable from {start} in map {maze.name!r}")
    table = _min_turns_table(grid, dist)

    path = [start]
    actions: list[int] = []
    row, col = start
    prev: int | None = None
    while (row, col) != maze.goal:
        d = dist[row, col]
        options: list[tuple[int, int]] = []  # (turns, action)
        for a, (dr, dc) in enumerate(MOVES):
            r, c = row + dr, col + dc
            if 0 <= r < height and 0 <= c < width and dist[r, c] == d - 1:
                turn = 0 if prev is None or a == prev else 1
                options.append((turn + int(table[r, c, a]), a))
        # min over (turns, action): fewest turns first, then the smallest action.
        _, a = min(options)
        actions.append(a)
        row, col = row + MOVES[a][0], col + MOVES[a][1]
        path.append((row, col))
        prev = a
    return Solution(
        length=len(actions),
        turns=count_turns(actions),
        euclidean_length=euclidean_length(actions),
        path=path,
        actions=actions,
    )


# -- the reward-optimal reference -------------------------------------------------


@dataclass(frozen=True)
class RewardOptimal:
    """The greedy path of the optimal policy for the env's reward at discount ``gamma``.

    Attributes:
        gamma: the discount.
        value: the optimal discounted return from the start, V*(start).
        loops: True when the greedy path never ends (it revisits a cell).
        length, turns: moves and turns to the end of the episode; None when it loops.
        reward_sum: undiscounted sum of the path's rewards; None when it loops.
        outcome: ``"goal"``, ``"obstacle"``, or ``"loop"``.
        path: the cells visited, start first; for a loop, up to and including
            the first repeated cell.
        actions: the actions taken along ``path``.
        cycle_length: moves in the repeated cycle (0 when the path ends).
        epsilon: the exploration rate of ``success_with_exploration``.
        steps: the episode limit of ``success_with_exploration``.
        success_with_exploration: exact probability that the greedy policy,
            with a uniformly random action with probability ``epsilon``,
            reaches the goal from the start within ``steps`` moves: the
            ceiling of a success rate measured with exploration on.
    """

    gamma: float
    value: float
    loops: bool
    length: int | None
    turns: int | None
    reward_sum: float | None
    outcome: str
    path: list[tuple[int, int]]
    actions: list[int]
    cycle_length: int
    epsilon: float
    steps: int
    success_with_exploration: float

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return {
            "gamma": self.gamma,
            "value": self.value,
            "loops": self.loops,
            "length": self.length,
            "turns": self.turns,
            "reward_sum": self.reward_sum,
            "outcome": self.outcome,
            "path": [[r, c] for r, c in self.path],
            "cycle_length": self.cycle_length,
            "epsilon": self.epsilon,
            "steps": self.steps,
            "success_with_exploration": self.success_with_exploration,
        }


def value_iteration(
    maze: MazeMap,
    gamma: float,
    rewards: Rewards | None = None,
    tol: float = 1e-9,
) -> tuple[np.ndarray, np.ndarray]:
    """Optimal action values of the env's reward and termination, with no time limit.

    Returns ``(V, Q)``: float64 [H * W] and [H * W, 8], ``Q[s, a] = r(s, a) +
    gamma * V(next)`` with V = 0 after the episode ends (goal or obstacle).
    Iterates until the largest change of V is below ``tol`` (a contraction for
    ``gamma < 1``: O(log(tol) / log(gamma)) sweeps of O(H * W * 8)).

    Raises:
        ValueError: ``gamma`` outside [0, 1).
    """
    if not 0.0 <= float(gamma) < 1.0:
        raise ValueError(f"gamma must be in [0, 1) (no time limit: 1 has no finite value), got {gamma!r}")
    nxt, reward = transitions(maze, rewards)
    n = maze.height * maze.width
    value = np.zeros(n + 2, dtype=np.float64)  # the two absorbing states stay 0
    while True:
        q = reward + float(gamma) * value[nxt]
        new = q.max(axis=1)
        change = float(np.max(np.abs(new - value[:n])))
        value[:n] = new
        if change < tol:
            return value[:n].copy(), reward + float(gamma) * value[nxt]


def greedy_actions(q: np.ndarray, nxt: np.ndarray, tol: float = 1e-7) -> np.ndarray:
    """int64 [N]: one optimal action per cell, ties broken toward the goal.

    The optimal actions of a cell are those within ``tol`` of its row's
    maximum of ``q`` (float64 [N, 8]; ``nxt`` int64 [N, 8] from
    :func:`envs.exact_success.transitions`, N = H * W). Exact ties are common:
    at gamma 0.8 every move that gets closer is worth 100 + 0.8 * 500 = 500,
    as much as the goal. Among them the action whose optimal continuation
    reaches the goal in the fewest moves wins (breadth-first over optimal
    actions, backward from the goal), then the lowest action index.
    """
    n = q.shape[0]
    optimal = q >= q.max(axis=1, keepdims=True) - tol
    # moves to the goal using optimal actions only; n: the goal, n + 1: an obstacle hit
    far = np.iinfo(np.int64).max // 2
    dist = np.full(n + 2, far, dtype=np.int64)
    dist[n] = 0
    while True:
        through = np.where(optimal, dist[nxt] + 1, far)
        best = np.minimum(dist[:n], through.min(axis=1))
        if np.array_equal(best, dist[:n]):
            break
        dist[:n] = best
    cost = np.where(optimal, dist[nxt], far + 1)  # a non-optimal action is never chosen
    return np.argmin(cost, axis=1)


def reward_optimal(
    maze: MazeMap,
    gamma: float,
    epsilon: float = 0.05,
    steps: int = DEFAULT_STEPS,
    rewards: Rewards | None = None,
) -> RewardOptimal:
    """The optimal policy's greedy path from the start at discount ``gamma``, and its success with exploration.

    Ties between optimal actions go to the one reaching the goal soonest, then
    to the lowest action index (:func:`greedy_actions`). See
    :class:`RewardOptimal` for the fields.
    """
    value, q = value_iteration(maze, gamma, rewards)
    nxt, reward = transitions(maze, rewards)
    policy = greedy_actions(q, nxt)
    width = maze.width
    n = maze.height * width
    state = maze.start[0] * width + maze.start[1]
    seen = {state: 0}
    path = [maze.start]
    actions: list[int] = []
    total = 0.0
    outcome = "loop"
    cycle = 0
    while True:
        a = int(policy[state])
        actions.append(a)
        total += float(reward[state, a])
        state = int(nxt[state, a])
        if state >= n:
            outcome = "goal" if state == n else "obstacle"
            path.append(maze.goal if state == n else (path[-1][0] + MOVES[a][0], path[-1][1] + MOVES[a][1]))
            break
        path.append(divmod(state, width))
        if state in seen:
            cycle = len(actions) - seen[state]
            break
        seen[state] = len(actions)
    probs = np.zeros((n, 8), dtype=np.float64)
    probs[np.arange(n), policy] = 1.0
    success = success_probability(maze, epsilon_mix(probs, epsilon), steps, nxt=nxt)
    loops = outcome == "loop"
    return RewardOptimal(
        gamma=float(gamma),
        value=float(value[maze.start[0] * width + maze.start[1]]),
        loops=loops,
        length=None if loops else len(actions),
        turns=None if loops else count_turns(actions),
        reward_sum=None if loops else total,
        outcome=outcome,
        path=[(int(r), int(c)) for r, c in path],
        actions=actions,
        cycle_length=cycle,
        epsilon=float(epsilon),
        steps=int(steps),
        success_with_exploration=success,
    )
