"""The oracle against an exhaustive search of all shortest paths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp import envs
from perdpp.envs import ACTIONS, MazeMap, count_turns, parse_map, solve


def _bfs(maze: MazeMap, source: tuple[int, int]) -> dict[tuple[int, int], int]:
    """Moves from ``source`` to every reachable cell: a plain BFS written apart from the oracle's."""
    dist = {source: 0}
    frontier = [source]
    while frontier:
        nxt = []
        for r, c in frontier:
            for dr, dc in ACTIONS.tolist():
                cell = (r + dr, c + dc)
                if (
                    0 <= cell[0] < maze.height
                    and 0 <= cell[1] < maze.width
                    and not maze.grid[cell]
                    and cell not in dist
                ):
                    dist[cell] = dist[(r, c)] + 1
                    nxt.append(cell)
        frontier = nxt
    return dist


def _exhaustive(maze: MazeMap, start: tuple[int, int]) -> tuple[int, int, list[int]] | None:
    """(length, min turns, lexicographically smallest min-turn actions) by enumeration.

    Lists every shortest path (each step one BFS layer nearer the goal from the
    start and one farther from it), then picks by (turns, actions) with
    ``min``: no dynamic programming, no tie-breaking logic to get wrong.
    Returns None if the goal is unreachable.
    """
    from_start, to_goal = _bfs(maze, start), _bfs(maze, maze.goal)
    if maze.goal not in from_start:
        return None
    length = from_start[maze.goal]
    found: list[list[int]] = []

    def dfs(cell: tuple[int, int], acts: list[int]) -> None:
        if cell == maze.goal:
            found.append(list(acts))
            return
        k = len(acts)
        for a, (dr, dc) in enumerate(ACTIONS.tolist()):
            nxt = (cell[0] + dr, cell[1] + dc)
            if from_start.get(nxt) == k + 1 and to_goal.get(nxt) == length - k - 1:
                acts.append(a)
                dfs(nxt, acts)
                acts.pop()

    dfs(start, [])
    assert all(len(acts) == length for acts in found)
    best = min(found, key=lambda acts: (count_turns(acts), acts))
    return length, count_turns(best), best


def test_exhaustive_reference_on_a_known_case() -> None:
    # 4 moves right along row 0, or detours; several 4-move paths exist, one is straight.
    maze = parse_map("S...G\n.....\n.....\n.....\n")
    assert _exhaustive(maze, maze.start) == (4, 0, [3, 3, 3, 3])


@st.composite
def _mazes(draw) -> MazeMap:
    h = draw(st.integers(4, 8))
    w = draw(st.integers(4, 8))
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
        "length": 4,
        "turns": 0,
        "euclidean_length": 4.0,
        "path": [[0, 0], [0, 1], [0, 2], [0, 3], [0, 4]],
    }


def test_lexicographic_tie_break() -> None:
    # From (0,0) to (2,2) in an open grid: [7, 7] is the only 0-turn 2-move path.
    # From (0,0) to (1,2): shortest paths have 2 moves and 1 turn: [3, 7] and [7, 3];
    # the lexicographically smaller action sequence is [3, 7].
    maze = parse_map("S...\n..G.\n....\n....\n")
    assert solve(maze).actions == [3, 7]


def test_custom_start_and_errors() -> None:
    maze = envs.load_map("map1-v0")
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
