"""What a multi-step target converges to on a known map, and whether its greedy policy loops.

A DQN agent that stores n-step returns without an off-policy correction (fixed n-step
DQN, Eq. 3.1, and the elastic step, whose segments are n-step returns of varying n) does
not learn the optimal values: the rewards inside a stored return were earned by the
epsilon-greedy behaviour, so its target is

    (T_n Q)(s, a) = r(s, a) + gamma * W_{n-1}(s'),
    W_0(s) = max_b Q(s, b),
    W_j(s) = sum_b pi_eps(b | s) * (r(s, b) + gamma * W_{j-1}(s'(s, b))),

with ``pi_eps`` epsilon-greedy on Q (ties: the lowest action index, as ``argmax``), and
W = 0 once an episode has ended (goal or obstacle). ``n = 1`` is the Bellman optimality
operator, whose fixed point is ``envs.oracle.value_iteration``'s. For ``n > 1`` the
target prices the risk of the next ``n - 1`` exploratory moves into the value: with this
maze's reward a random move into an obstacle ends the episode at -500, so routes beside
obstacles lose value against open ground, where a cycle of "closer" moves earns
+100 three times for one -100.

:func:`fixed_point` iterates ``Q <- T_n Q`` on the map (no time limit, as the agents
bootstrap through truncation) and :func:`greedy_outcome` follows the greedy policy of
the result from the start: does it reach the goal, hit an obstacle, or loop. No function
approximation and no sampling: what remains is the target itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perdpp.envs.exact_success import transitions
from perdpp.envs.maze_map import MazeMap


@dataclass(frozen=True)
class TargetOutcome:
    """The greedy policy of a target's fixed point, followed from the map's start.

    Attributes:
        n, gamma, epsilon: the target (rewards per stored transition, discount, behaviour's exploration).
        converged: the iteration met its tolerance (False: ``sweeps`` ran out; the policy is still reported).
        sweeps: iterations run.
        value: max_a Q(start, a) at the fixed point, in paper reward units.
        outcome: ``"goal"``, ``"obstacle"`` or ``"loop"``.
        length: moves to the goal or obstacle; for a loop, moves until the first repeated cell.
        cycle_length: moves in the repeated cycle (0 when the path ends).
        path: the cells visited, start first.
    """

    n: int
    gamma: float
    epsilon: float
    converged: bool
    sweeps: int
    value: float
    outcome: str
    length: int
    cycle_length: int
    path: list[tuple[int, int]]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return {
            "n": self.n,
            "gamma": self.gamma,
            "epsilon": self.epsilon,
            "converged": self.converged,
            "sweeps": self.sweeps,
            "value": self.value,
            "outcome": self.outcome,
            "length": self.length,
            "cycle_length": self.cycle_length,
            "path": [[r, c] for r, c in self.path],
        }


def _policy_probs(q: np.ndarray, epsilon: float) -> np.ndarray:
    """Epsilon-greedy action probabilities [N, 8] on ``q`` (greedy = lowest index of the row maximum)."""
    n, a = q.shape
    probs = np.full((n, a), epsilon / a)
    probs[np.arange(n), q.argmax(axis=1)] += 1.0 - epsilon
    return probs


def apply_target(
    q: np.ndarray, nxt: np.ndarray, reward: np.ndarray, n: int, gamma: float, epsilon: float
) -> np.ndarray:
    """One application of T_n (module docstring) to ``q`` float64 [N, 8]; returns the new [N, 8]."""
    size = q.shape[0]
    w = np.zeros(size + 2)  # the two absorbing states (goal, obstacle) stay 0
    w[:size] = q.max(axis=1)
    probs = _policy_probs(q, epsilon)
    for _ in range(n - 1):
        inner = np.zeros(size + 2)
        inner[:size] = (probs * (reward + gamma * w[nxt])).sum(axis=1)
        w = inner
    return reward + gamma * w[nxt]


def fixed_point(
    maze: MazeMap, n: int, gamma: float, epsilon: float, tol: float = 1e-9, max_sweeps: int = 20000
) -> tuple[np.ndarray, bool, int]:
    """Iterate ``Q <- T_n Q`` from Q = 0 until the largest change is below ``tol``.

    Returns ``(Q [H * W, 8] in paper reward units, converged, sweeps)``. For n = 1 this
    is value iteration (a gamma-contraction); for n > 1 the behaviour policy moves with
    Q, so convergence is checked, not assumed.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n!r}")
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {gamma!r}")
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"epsilon must be in [0, 1], got {epsilon!r}")
    nxt, reward = transitions(maze)
    q = np.zeros(reward.shape)
    for sweep in range(1, max_sweeps + 1):
        new = apply_target(q, nxt, reward, n, gamma, epsilon)
        change = float(np.max(np.abs(new - q)))
        q = new
        if change < tol:
            return q, True, sweep
    return q, False, max_sweeps


def greedy_outcome(maze: MazeMap, n: int, gamma: float, epsilon: float) -> TargetOutcome:
    """Where the greedy policy of T_n's fixed point leads from the start (see :class:`TargetOutcome`)."""
    q, converged, sweeps = fixed_point(maze, n, gamma, epsilon)
    nxt, _ = transitions(maze)
    width, size = maze.width, maze.height * maze.width
    state = maze.start[0] * width + maze.start[1]
    seen = {state: 0}
    path = [maze.start]
    moves, cycle, outcome = 0, 0, "loop"
    while True:
        state = int(nxt[state, int(q[state].argmax())])
        moves += 1
        if state >= size:
            outcome = "goal" if state == size else "obstacle"
            break
        path.append(divmod(state, width))
        if state in seen:
            cycle = moves - seen[state]
            break
        seen[state] = moves
    start = maze.start[0] * width + maze.start[1]
    return TargetOutcome(
        n=int(n),
        gamma=float(gamma),
        epsilon=float(epsilon),
        converged=converged,
        sweeps=sweeps,
        value=float(q[start].max()),
        outcome=outcome,
        length=moves,
        cycle_length=cycle,
        path=[(int(r), int(c)) for r, c in path],
    )


def loop_value(maze: MazeMap, gamma: float, tol: float = 1e-9) -> tuple[float, float]:
    """``(V*(start), best value from the start among policies that never enter the goal)``, paper units.

    The second is value iteration with every move into the goal removed, so what is left
    to earn is "closer" rewards, through cycles that step away from the goal and back:
    how much a loop pays against the goal under the one-step (optimal) target.
    """
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {gamma!r}")
    nxt, reward = transitions(maze)
    size = reward.shape[0]
    into_goal = nxt == size
    start = maze.start[0] * maze.width + maze.start[1]
    out = []
    for forbid in (False, True):
        value = np.zeros(size + 2)
        while True:
            q = reward + gamma * value[nxt]
            if forbid:
                q = np.where(into_goal, -np.inf, q)
            new = q.max(axis=1)
            change = float(np.max(np.abs(new - value[:size])))
            value[:size] = new
            if change < tol:
                break
        out.append(float(value[start]))
    return out[0], out[1]
