"""The uncorrected n-step target's fixed point, against value iteration and a direct enumeration."""

from __future__ import annotations

import numpy as np
import pytest

from perdpp import envs
from perdpp.envs import parse_map
from perdpp.envs.exact_success import transitions
from perdpp.envs.oracle import value_iteration
from perdpp.envs.target_fixed_point import apply_target, fixed_point, greedy_outcome
from perdpp.envs.target_fixed_point import loop_value as loop_value_fn

TINY = parse_map("S.#.\n..#.\n....\n#..G\n")


def _naive_target(
    q: np.ndarray, nxt: np.ndarray, reward: np.ndarray, n: int, gamma: float, eps: float, s: int, a: int
) -> float:
    """T_n Q(s, a) by expanding every branch of the n - 1 behaviour moves (a tree, not the recursion on W)."""
    size = q.shape[0]
    greedy = q.argmax(axis=1)

    def tail(state: int, left: int) -> float:  # expected discounted rest from ``state`` with ``left`` moves
        if state >= size:
            return 0.0
        if left == 0:
            return float(q[state].max())
        return sum(
            (eps / 8 + (1.0 - eps) * (b == greedy[state]))
            * (reward[state, b] + gamma * tail(int(nxt[state, b]), left - 1))
            for b in range(8)
        )

    return float(reward[s, a]) + gamma * tail(int(nxt[s, a]), n - 1)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_apply_target_matches_enumeration(n: int) -> None:
    nxt, reward = transitions(TINY)
    rng = np.random.default_rng(n)
    q = rng.normal(scale=100.0, size=reward.shape)
    out = apply_target(q, nxt, reward, n, 0.9, 0.2)
    free = [
        r * TINY.width + c
        for r in range(TINY.height)
        for c in range(TINY.width)
        if not TINY.grid[r, c] and (r, c) != TINY.goal
    ]
    for s in free:
        for a in range(8):
            assert out[s, a] == pytest.approx(_naive_target(q, nxt, reward, n, 0.9, 0.2, s, a), rel=1e-9, abs=1e-9)


def test_one_step_is_value_iteration() -> None:
    maze = envs.load_map("map2")
    q, converged, _ = fixed_point(maze, 1, 0.9, 0.05)
    _, q_vi = value_iteration(maze, 0.9, tol=1e-10)
    assert converged and np.allclose(q, q_vi, atol=1e-6)


def test_no_exploration_leaves_the_optimal_values() -> None:
    # With a greedy behaviour T_n is the optimality operator applied n times: the same fixed point.
    q1, _, _ = fixed_point(TINY, 1, 0.8, 0.0)
    q3, converged, _ = fixed_point(TINY, 3, 0.8, 0.0)
    assert converged and np.allclose(q1, q3, atol=1e-6)


def test_exploration_risk_lowers_multi_step_values() -> None:
    maze = envs.load_map("map3")
    one = greedy_outcome(maze, 1, 0.9, 0.3)
    three = greedy_outcome(maze, 3, 0.9, 0.3)
    assert one.outcome == "goal" and three.value < one.value
    assert three.outcome in {"goal", "obstacle", "loop"} and three.length >= 1


def test_bad_arguments() -> None:
    for kwargs in ({"n": 0}, {"gamma": 1.0}, {"epsilon": 1.5}):
        args = {"n": 2, "gamma": 0.9, "epsilon": 0.1, **kwargs}
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            fixed_point(TINY, **args)


def test_loop_value_is_below_the_optimum_and_exact_on_a_corridor() -> None:
    maze = envs.load_map("map1")
    best, no_goal = loop_value_fn(maze, 0.9)
    _, q = value_iteration(maze, 0.9)
    assert best == pytest.approx(q[maze.start[0] * 16 + maze.start[1]].max(), abs=1e-6)
    assert no_goal <= best
    # On an open 4x4 map a back-and-forth policy (right: closer +100, left: farther -100, ...) never enters
    # the goal, so the best such value is at least its discounted return, and below the optimum.
    open4 = parse_map("S...\n....\n....\n...G\n")
    b, ng = loop_value_fn(open4, 0.9)
    assert 100 / (1 + 0.9) - 1e-9 <= ng < b
