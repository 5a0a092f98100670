"""envs.criteria's measures against hand-made maps and naive references, and the verdict rules."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp.envs import ACTIONS, MazeEnv, MazeMap, parse_map
from perdpp.envs import criteria as C
from perdpp.envs.grid_search import UNREACHABLE, bfs_distances
from perdpp.envs.starts import valid_starts


def _env_table(maze: MazeMap) -> dict[tuple[int, int], list[tuple[float, object]]]:
    """(reward, outcome) per action for every cell the agent can stand on, read off the env itself.

    outcome: the next cell, "goal" or "hit". Independent of envs.exact_success's tabulation.
    """
    env = MazeEnv(maze, max_episode_steps=10)
    table = {}
    for cell in valid_starts(maze).tolist():
        cell = (int(cell[0]), int(cell[1]))
        row = []
        for a in range(8):
            env.reset(options={"start": cell})
            _, reward, terminated, _, info = env.step(a)
            pos = tuple(int(x) for x in env.unwrapped._pos[0])
            outcome = ("goal" if info["success"] else "hit") if terminated else pos
            row.append((float(reward), outcome))
        table[cell] = row
    return table


def _naive_myopic(maze: MazeMap, eps: float = 0.05, steps: int = 100) -> float:
    """The myopic policy's success within ``steps`` moves, by a dict-of-cells propagation."""
    table = _env_table(maze)
    mass = {maze.start: 1.0}
    success = 0.0
    for _ in range(steps):
        new: dict[tuple[int, int], float] = {}
        for cell, p in mass.items():
            rewards = [r for r, _ in table[cell]]
            best = [a for a in range(8) if rewards[a] == max(rewards)]
            for a in range(8):
                q = p * ((1 - eps) * (a in best) / len(best) + eps / 8)
                outcome = table[cell][a][1]
                if outcome == "goal":
                    success += q
                elif outcome != "hit":
                    new[outcome] = new.get(outcome, 0.0) + q
        mass = new
    return success


def _connected_without(maze: MazeMap, removed: set[tuple[int, int]]) -> bool:
    grid = maze.grid.copy()
    for cell in removed:
        grid[cell] = True
    return bfs_distances(grid, maze.start)[maze.goal] != UNREACHABLE


def _naive_routes(maze: MazeMap) -> int:
    """Menger: the fewest cells (not S, G) whose removal cuts S from G, plus one for a direct S-G move."""
    adjacent = max(abs(maze.start[0] - maze.goal[0]), abs(maze.start[1] - maze.goal[1])) == 1
    cells = [
        (r, c)
        for r in range(maze.height)
        for c in range(maze.width)
        if not maze.grid[r, c] and (r, c) not in (maze.start, maze.goal)
    ]
    if adjacent:
        # a direct move is its own route; cut the rest by forbidding it: a cut must separate S and G otherwise
        def cut(removed: set) -> bool:
            grid = maze.grid.copy()
            for cell in removed:
                grid[cell] = True
            # BFS that never takes the direct S-G move
            seen, frontier = {maze.start}, [maze.start]
            while frontier:
                nxt = []
                for r, c in frontier:
                    for dr, dc in ACTIONS.tolist():
                        cell = (r + dr, c + dc)
                        if (
                            0 <= cell[0] < maze.height
                            and 0 <= cell[1] < maze.width
                            and not grid[cell]
                            and cell not in seen
                            and not ((r, c) == maze.start and cell == maze.goal)
                        ):
                            seen.add(cell)
                            nxt.append(cell)
                frontier = nxt
            return maze.goal not in seen
    else:

        def cut(removed: set) -> bool:
            return not _connected_without(maze, removed)

    for k in range(len(cells) + 1):
        if any(cut(set(sub)) for sub in itertools.combinations(cells, k)):
            return k + int(adjacent)
    raise AssertionError("unreachable")


@st.composite
def _small_mazes(draw) -> MazeMap:
    h, w = draw(st.integers(4, 5)), draw(st.integers(4, 5))
    seed = draw(st.integers(0, 2**32 - 1))
    density = draw(st.sampled_from([0.0, 0.2, 0.35, 0.5]))
    rng = np.random.default_rng(seed)
    grid = rng.random((h, w)) < density
    a, b = rng.permutation(h * w)[:2]
    start, goal = divmod(int(a), w), divmod(int(b), w)
    grid[start] = grid[goal] = False
    maze = MazeMap("small", grid, start, goal)
    if bfs_distances(grid, start)[goal] == UNREACHABLE:
        grid = np.zeros((h, w), bool)
        maze = MazeMap("small", grid, start, goal)
    return maze


@settings(max_examples=25, deadline=None)
@given(maze=_small_mazes())
def test_myopic_success_matches_naive_propagation_through_the_env(maze: MazeMap) -> None:
    assert C.myopic_success(maze) == pytest.approx(_naive_myopic(maze), abs=1e-12)


def test_myopic_success_by_hand() -> None:
    # S's only free neighbour is G; five moves leave the grid (stay), two hit obstacles.
    maze = parse_map("SG##\n####\n####\n###.\n")
    p_goal = 0.95 + 0.05 / 8
    p_stay = 5 * 0.05 / 8
    expected = p_goal * (1 - p_stay**100) / (1 - p_stay)
    assert C.myopic_success(maze) == pytest.approx(expected, rel=1e-12)
    # ties: two closer moves, uniform between them; within 1 move only the direct one succeeds
    open_maze = parse_map("S...\n....\n..G.\n....\n")
    assert C.myopic_success(open_maze, steps=1) == 0.0
    two = C.myopic_success(open_maze, steps=2)
    assert 0 < two < 1


def test_myopic_policy_rows_and_ties() -> None:
    maze = parse_map("S...\n....\n..G.\n....\n")
    probs = C.myopic_policy(maze)
    assert np.allclose(probs.sum(axis=1), 1.0)
    # at S (0, 0) toward G (2, 2): down, right, down-right are closer (+100); uniform over those three
    row = probs[0]
    best = [1, 3, 7]
    for a in range(8):
        assert row[a] == pytest.approx(0.95 / 3 * (a in best) + 0.05 / 8)
    # next to the goal the goal move (+500) is the only best action
    assert probs[1 * 4 + 2][1] == pytest.approx(0.95 + 0.05 / 8)


@settings(max_examples=25, deadline=None)
@given(maze=_small_mazes())
def test_routes_match_brute_force_min_vertex_cut(maze: MazeMap) -> None:
    assert C.vertex_disjoint_routes(maze) == _naive_routes(maze)


def test_routes_by_hand() -> None:
    assert C.vertex_disjoint_routes(parse_map("S#..\n.#..\n.#..\n...G\n")) == 1  # one gap under the wall
    assert C.vertex_disjoint_routes(parse_map("S...\n....\n....\n...G\n")) == 3  # a corner has 3 neighbours
    assert C.vertex_disjoint_routes(parse_map("S...\n.#..\n....\n...G\n")) == 2
    # a diagonal passes between two diagonally touching obstacles, as in the env
    assert C.vertex_disjoint_routes(parse_map("S#..\n#...\n....\n...G\n")) == 1
    assert C.vertex_disjoint_routes(parse_map("SG..\n....\n....\n....\n")) == 3  # direct + via (1, 0) and (1, 1)


def test_start_free_neighbours() -> None:
    maze = parse_map("S#..\n#...\n....\n...G\n")
    assert C.free_neighbours(maze, maze.start) == 1
    assert C.free_neighbours(maze, (2, 2)) == 8


def test_steepest_descent_by_hand() -> None:
    open_maze = parse_map("S...\n....\n....\n...G\n")
    assert C.steepest_descent(open_maze) == [(0, 0), (1, 1), (2, 2), (3, 3)]
    # a wall in front: from (1, 1) the diagonal is blocked; down (1) and right (3) tie at the same
    # distance, the lower action index wins; then stuck in the pocket
    pocket = parse_map("S.....\n......\n..#...\n.#....\n#.....\n.....G\n")
    path = C.steepest_descent(pocket)
    assert path[:2] == [(0, 0), (1, 1)]
    assert path[2] == (2, 1)  # down, not right (1, 2): ties to the lower action index
    stuck = C.steepest_descent(parse_map("S...\n..#.\n.##.\n...G\n"))
    assert stuck == [(0, 0), (1, 1)]  # every neighbour of (1, 1) nearer the goal is an obstacle: it stops


def test_every_route_enters_and_quadrants() -> None:
    maze = parse_map("S.......\n........\n........\n........\n....####\n........\n........\n.......G\n")
    lower_left = C.quadrant_masks(8, 8)["lower_left"]
    assert lower_left[4:, :4].all() and lower_left.sum() == 16
    assert C.every_route_enters(maze, lower_left)
    opened = parse_map("S.......\n........\n........\n........\n....###.\n........\n........\n.......G\n")
    assert not C.every_route_enters(opened, lower_left)
    m = C.measure(maze)
    assert m.quadrants == {"upper_left": 0.0, "upper_right": 0.0, "lower_left": 0.0, "lower_right": 0.25}
    assert m.lower_left_ratio == 0.0 and m.lower_left_forced


def _base(role: int) -> C.Measures:
    start, goal = C.START_GOAL[role]
    return C.Measures(
        height=16,
        width=16,
        start=start,
        goal=goal,
        density={1: 0.30, 2: 0.15, 3: 0.15}[role],
        quadrants={q: 0.1 for q in C.QUADRANTS} | {"lower_left": 0.3 if role == 3 else 0.1},
        lower_left_ratio=3.0 if role == 3 else 1.0,
        shortest=17,
        routes=3,
        start_free_neighbours=5,
        myopic_success={1: 0.5, 2: 0.6, 3: 0.1}[role],
        descent_end=(10, 3) if role == 3 else (14, 14),
        descent_moves=10,
        lower_left_forced=role == 3,
    )


def _holds(role: int, m: C.Measures, *refs: C.Measures) -> dict[str, bool | None]:
    return {v.criterion: v.holds for v in C.check(role, m, *refs)}


def test_check_passes_a_conforming_set_and_marks_what_does_not_apply() -> None:
    m1, m2, m3 = _base(1), _base(2), _base(3)
    assert _holds(1, m1, None, m2) == {
        "C0": True,
        "C1": True,
        "C2": True,
        "C3": True,
        "C4": True,
        "C5": None,
        "C6": None,
    }
    assert _holds(3, m3, m1, m2) == {"C0": True, "C1": True, "C2": True, "C3": None, "C4": None, "C5": True, "C6": True}
    assert C.all_hold(C.check(2, m2, m1))


@pytest.mark.parametrize(
    ("role", "change", "criterion"),
    [
        (1, {"start": (0, 0)}, "C0"),
        (1, {"shortest": 24}, "C1"),
        (3, {"height": 17}, "C1"),
        (1, {"density": 0.36}, "C2"),
        (2, {"density": 0.19}, "C2"),
        (3, {"lower_left_ratio": 1.9}, "C2"),
        (1, {"routes": 1}, "C3"),
        (2, {"start_free_neighbours": 2}, "C3"),
        (1, {"myopic_success": 0.19}, "C4"),
        (1, {"myopic_success": 0.25}, "C4"),  # 0.25 / 0.6 < 0.5
        (2, {"myopic_success": 1.1}, "C4"),  # 0.5 / 1.1 < 0.5
        (3, {"descent_end": (7, 3)}, "C5"),
        (3, {"myopic_success": 0.009}, "C5"),
        (3, {"myopic_success": 0.26}, "C5"),  # above half of min(0.5, 0.6)
        (3, {"lower_left_forced": False}, "C6"),
    ],
)
def test_each_criterion_can_fail(role: int, change: dict, criterion: str) -> None:
    refs = (_base(1), _base(2))
    m = dataclasses.replace(_base(role), **change)
    holds = _holds(role, m, *refs)
    assert holds[criterion] is False
    assert all(v is not False for k, v in holds.items() if k != criterion)


def test_density_comparison_1_7x() -> None:
    sparse = dataclasses.replace(_base(2), density=0.18)
    assert _holds(1, dataclasses.replace(_base(1), density=0.30), None, sparse)["C2"] is False  # 0.30 < 1.7 * 0.18
    assert _holds(2, sparse, dataclasses.replace(_base(1), density=0.31))["C2"] is True


def test_measure_reports_json_ready_fields() -> None:
    m = C.measure(parse_map("S...\n....\n....\n...G\n"))
    d = m.to_dict()
    assert d["start"] == [0, 0] and d["descent_end"] == [3, 3] and d["shortest"] == 3
    assert d["lower_left_ratio"] is None  # no obstacles outside the lower left: undefined ratio
    assert math.isclose(d["myopic_success"], C.myopic_success(parse_map("S...\n....\n....\n...G\n")))
