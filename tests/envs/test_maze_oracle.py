"""The oracle against an exhaustive search of all shortest paths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import envs
from envs import ACTIONS, MazeMap, count_turns, parse_map, solve


def _exhaustive(maze: MazeMap, start: tuple[int, int]) -> tuple[int, int, list[int]] | None:
    """(length, min turns, lexicographically smallest min-turn actions) by brute force.

    Iterative deepening over simple walks (a shortest path never revisits a
    cell), pruned only by the Chebyshev distance, a bound independent of the
    oracle's BFS. Returns None if the goal is unreachable within H*W moves.
    """
    h, w = maze.grid.shape
    gr, gc = maze.goal
    moves = ACTIONS.tolist()
    for depth in range(1, h * w):
        found: list[list[int]] = []

        def dfs(r: int, c: int, left: int, seen: set, acts: list[int]) -> None:
            if (r, c) == (gr, gc):
                if left == 0:
                    found.append(list(acts))
                return
            if max(abs(gr - r), abs(gc - c)) > left:
                return
            for a, (dr, dc) in enumerate(moves):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and not maze.grid[rr, cc] and (rr, cc) not in seen:
                    seen.add((rr, cc))
                    acts.append(a)
                    dfs(rr, cc, left - 1, seen, acts)
                    acts.pop()
                    seen.discard((rr, cc))

        dfs(start[0], start[1], depth, {start}, [])
        if found:
            best = min(found, key=lambda acts: (count_turns(acts), acts))
            return depth, count_turns(best), best
    return None


@st.composite
def _mazes(draw) -> MazeMap:
    h = draw(st.integers(4, 6))
    w = draw(st.integers(4, 7))
    density = draw(st.sampled_from([0.0, 0.15, 0.3, 0.45]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    grid = rng.random((h, w)) < density
    cells = rng.permutation(h * w)[:2]
    start, goal = divmod(int(cells[0]), w), divmod(int(cells[1]), w)
    grid[start] = grid[goal] = False
    return MazeMap("random", grid, start, goal)


@settings(max_examples=200, deadline=None)
@given(_mazes())
def test_oracle_equals_exhaustive_search(maze: MazeMap) -> None:
    want = _exhaustive(maze, maze.start)
    if want is None:
        with pytest.raises(ValueError, match="unreachable"):
            solve(maze)
        return
    length, turns, actions = want
    sol = solve(maze)
    assert (sol.length, sol.turns, sol.actions) == (length, turns, actions)
    assert len(sol.path) == sol.length + 1
    assert sol.path[0] == maze.start and sol.path[-1] == maze.goal
    for (r0, c0), (r1, c1), a in zip(sol.path, sol.path[1:], sol.actions):
        assert (r1 - r0, c1 - c0) == tuple(ACTIONS[a].tolist())
        assert not maze.grid[r1, c1]
    diagonal = sum(1 for a in sol.actions if a >= 4)
    assert sol.euclidean_length == pytest.approx(sol.length - diagonal + diagonal * math.sqrt(2))


def test_count_turns() -> None:
    assert count_turns([]) == 0
    assert count_turns([3]) == 0
    assert count_turns([3, 3, 3]) == 0
    assert count_turns([3, 7, 7, 3, 1]) == 3


def test_min_turns_beats_other_shortest_paths() -> None:
    # Straight right along row 0 and a zig-zag both take 4 moves; the oracle
    # must pick the straight one (0 turns).
    maze = parse_map("S...G\n.....\n.....\n.....\n")
    sol = solve(maze)
    assert (sol.length, sol.turns, sol.actions) == (4, 0, [3, 3, 3, 3])
    assert sol.to_dict() == {
        "length": 4, "turns": 0, "euclidean_length": 4.0,
        "path": [[0, 0], [0, 1], [0, 2], [0, 3], [0, 4]],
    }


def test_lexicographic_tie_break() -> None:
    # From (0,0) to (2,2) in an open grid: [7, 7] is the only 0-turn 2-move path.
    # From (0,0) to (1,2): shortest paths have 2 moves and 1 turn: [3, 7] and [7, 3];
    # the lexicographically smaller action sequence is [3, 7].
    maze = parse_map("S...\n..G.\n....\n....\n")
    assert solve(maze).actions == [3, 7]


def test_custom_start_and_errors() -> None:
    maze = envs.load_map("map1")
    assert solve(maze, start=maze.start) == solve(maze)
    assert solve(maze, start=(13, 15)).length == 1
    with pytest.raises(ValueError, match="obstacle"):
        solve(maze, start=(0, 4))
    with pytest.raises(ValueError, match="outside"):
        solve(maze, start=(16, 0))
    walled = MazeMap("walled", np.array([[0, 1, 0, 0], [1, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]], bool), (3, 3), (2, 2))
    with pytest.raises(ValueError, match="unreachable"):
        solve(walled, start=(0, 0))


def test_solve_large_map_is_fast_enough() -> None:
    maze = envs.generate(128, 128, 0.25, seed=0)
    sol = solve(maze)
    assert sol.length >= 127 and sol.path[-1] == maze.goal
