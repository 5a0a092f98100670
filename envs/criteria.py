"""The paper maps' criteria C0-C6 and the measures they test (``envs/maps/README.md``).

:func:`measure` computes, for any map, the quantities the paper's text speaks
of: obstacle density overall and per quadrant, the oracle's shortest path, the
number of vertex-disjoint start-goal routes, the start's free neighbours, the
exact success probability of the myopic policy, where steepest descent ends,
and whether every route must enter the lower-left quadrant.
:func:`check` turns them into verdicts on C0-C6 for the map playing the role
of the paper's Map 1, 2 or 3.

Moves are the env's: 8-connected, a move lands inside the grid on a free cell,
a diagonal checks only its destination.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass

import numpy as np

from perdpp.envs.dynamics import ACTIONS
from perdpp.envs.exact_success import DEFAULT_STEPS, epsilon_mix, success_probability, transitions
from perdpp.envs.grid_search import UNREACHABLE, bfs_distances
from perdpp.envs.maze_map import MazeMap

#: The paper's maps, as roles 1, 2, 3.
ROLES: tuple[int, ...] = (1, 2, 3)
#: The paper's best learned path per map (Tables 3.3 and 3.4), in moves.
PAPER_BEST: dict[int, int] = {1: 23, 2: 25, 3: 19}
#: (start, goal) per role: where the first reconstruction put them (C0).
START_GOAL: dict[int, tuple[tuple[int, int], tuple[int, int]]] = {
    1: ((1, 1), (14, 14)),
    2: ((0, 0), (15, 15)),
    3: ((1, 1), (14, 14)),
}
SIZE = (16, 16)
MYOPIC_EPSILON = 0.05
QUADRANTS: tuple[str, ...] = ("upper_left", "upper_right", "lower_left", "lower_right")


@dataclass(frozen=True)
class Measures:
    """What :func:`measure` finds on one map.

    Attributes:
        height, width: grid size; start, goal: (row, col).
        density: obstacle share of all cells.
        quadrants: obstacle share per quadrant (split at row H // 2, column W // 2).
        lower_left_ratio: lower-left density over the density of the other three
            quadrants together (inf when those hold no obstacle).
        shortest: the oracle's fewest moves from start to goal.
        routes: vertex-disjoint start-goal routes.
        start_free_neighbours: the start's in-grid free neighbours (0..8).
        myopic_success: exact probability that the myopic policy reaches the
            goal within 100 moves (:func:`myopic_success`).
        descent_end: where :func:`steepest_descent` stops; descent_moves: its moves.
        lower_left_forced: every start-goal route enters the lower-left quadrant.
    """

    height: int
    width: int
    start: tuple[int, int]
    goal: tuple[int, int]
    density: float
    quadrants: dict[str, float]
    lower_left_ratio: float
    shortest: int
    routes: int
    start_free_neighbours: int
    myopic_success: float
    descent_end: tuple[int, int]
    descent_moves: int
    lower_left_forced: bool

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form (cells as [row, col])."""
        out = asdict(self)
        for key in ("start", "goal", "descent_end"):
            out[key] = list(out[key])
        if not np.isfinite(self.lower_left_ratio):
            out["lower_left_ratio"] = None
        return out


@dataclass(frozen=True)
class Verdict:
    """One criterion on one map: ``holds`` is None where the criterion does not apply to the role."""

    criterion: str
    holds: bool | None
    detail: str


# -- measures ----------------------------------------------------------------------


def quadrant_masks(height: int, width: int) -> dict[str, np.ndarray]:
    """bool [H, W] per quadrant, split at row ``H // 2`` and column ``W // 2`` (lower-left = rows >= H//2,
    cols < W//2)."""
    rows, cols = np.indices((height, width))
    top, left = rows < height // 2, cols < width // 2
    return {
        "upper_left": top & left,
        "upper_right": top & ~left,
        "lower_left": ~top & left,
        "lower_right": ~top & ~left,
    }


def free_neighbours(maze: MazeMap, cell: tuple[int, int]) -> int:
    """How many of ``cell``'s 8 neighbours are inside the grid and free."""
    count = 0
    for dr, dc in ACTIONS.tolist():
        r, c = cell[0] + dr, cell[1] + dc
        if 0 <= r < maze.height and 0 <= c < maze.width and not maze.grid[r, c]:
            count += 1
    return count


def vertex_disjoint_routes(maze: MazeMap) -> int:
    """The largest number of start-goal paths sharing no cell but the start and the goal.

    Maximum flow (Edmonds-Karp) on the move graph with every free cell other
    than start and goal split into an in-node and an out-node joined by an arc
    of capacity 1; a direct start-goal move is one arc of capacity 1, so it
    counts as one route. The flow is at most 8, so at most 8 augmenting
    breadth-first searches: O(H * W).
    """
    height, width = maze.height, maze.width
    n = height * width
    s = maze.start[0] * width + maze.start[1]
    t = maze.goal[0] * width + maze.goal[1]
    free = ~maze.grid.ravel()
    # node 2k = cell k's in-node, 2k + 1 its out-node; capacities in a dict of dicts.
    cap: dict[int, dict[int, int]] = {}

    def arc(u: int, v: int, c: int) -> None:
        cap.setdefault(u, {})[v] = cap.get(u, {}).get(v, 0) + c
        cap.setdefault(v, {}).setdefault(u, 0)

    big = 8
    for k in range(n):
        if not free[k]:
            continue
        arc(2 * k, 2 * k + 1, big if k in (s, t) else 1)
        row, col = divmod(k, width)
        for dr, dc in ACTIONS.tolist():
            r, c = row + dr, col + dc
            if 0 <= r < height and 0 <= c < width and free[r * width + c]:
                arc(2 * k + 1, 2 * (r * width + c), 1)
    source, sink = 2 * s + 1, 2 * t
    flow = 0
    while True:
        parent = {source: source}
        queue = deque([source])
        while queue and sink not in parent:
            u = queue.popleft()
            for v, c in cap[u].items():
                if c > 0 and v not in parent:
                    parent[v] = u
                    queue.append(v)
        if sink not in parent:
            return flow
        v = sink
        while v != source:
            u = parent[v]
            cap[u][v] -= 1
            cap[v][u] += 1
            v = u
        flow += 1


def myopic_policy(maze: MazeMap, epsilon: float = MYOPIC_EPSILON) -> np.ndarray:
    """Action probabilities float64 [H * W, 8] of the myopic policy.

    In every cell: with probability ``1 - epsilon`` an action drawn uniformly
    from those with the best immediate reward (the env's reward, eq. 3.2), with
    probability ``epsilon`` one of the 8 actions uniformly.
    """
    _, reward = transitions(maze)
    best = reward == reward.max(axis=1, keepdims=True)
    return epsilon_mix(best / best.sum(axis=1, keepdims=True), epsilon)


def myopic_success(maze: MazeMap, epsilon: float = MYOPIC_EPSILON, steps: int = DEFAULT_STEPS) -> float:
    """Exact probability that the myopic policy reaches the goal from the start within ``steps`` moves."""
    return success_probability(maze, myopic_policy(maze, epsilon), steps)


def steepest_descent(maze: MazeMap) -> list[tuple[int, int]]:
    """Cells visited from the start by steepest descent on the Euclidean distance to the goal.

    Each move goes to the free in-grid neighbour nearest the goal (ties to the
    lowest action index), while that is strictly nearer than the current cell;
    the walk stops where no move reduces the distance, or at the goal. It
    cannot revisit a cell (the distance falls every move), so it ends.
    """
    (r, c), (gr, gc) = maze.start, maze.goal
    path = [(r, c)]
    while (r, c) != maze.goal:
        here = (gr - r) ** 2 + (gc - c) ** 2
        best: tuple[int, int, int] | None = None
        for dr, dc in ACTIONS.tolist():
            rr, cc = r + dr, c + dc
            if 0 <= rr < maze.height and 0 <= cc < maze.width and not maze.grid[rr, cc]:
                d = (gr - rr) ** 2 + (gc - cc) ** 2
                if d < here and (best is None or d < best[0]):
                    best = (d, rr, cc)
        if best is None:
            break
        _, r, c = best
        path.append((r, c))
    return path


def every_route_enters(maze: MazeMap, region: np.ndarray) -> bool:
    """True if no start-goal path avoids ``region`` (bool [H, W]); True as well when start or goal lies in it."""
    if region[maze.start] or region[maze.goal]:
        return True
    return bool(bfs_distances(maze.grid | region, maze.start)[maze.goal] == UNREACHABLE)


def measure(maze: MazeMap) -> Measures:
    """Every measure the criteria test, for any map (see :class:`Measures`)."""
    masks = quadrant_masks(maze.height, maze.width)
    quadrants = {q: float(maze.grid[m].mean()) for q, m in masks.items()}
    ll = masks["lower_left"]
    rest = float(maze.grid[~ll].mean())
    ratio = quadrants["lower_left"] / rest if rest > 0 else float("inf")
    shortest = int(bfs_distances(maze.grid, maze.start)[maze.goal])
    descent = steepest_descent(maze)
    return Measures(
        height=maze.height,
        width=maze.width,
        start=maze.start,
        goal=maze.goal,
        density=maze.density,
        quadrants=quadrants,
        lower_left_ratio=ratio,
        shortest=shortest,
        routes=vertex_disjoint_routes(maze),
        start_free_neighbours=free_neighbours(maze, maze.start),
        myopic_success=myopic_success(maze),
        descent_end=descent[-1],
        descent_moves=len(descent) - 1,
        lower_left_forced=every_route_enters(maze, ll),
    )


# -- criteria ----------------------------------------------------------------------


def _in_lower_left(m: Measures, cell: tuple[int, int]) -> bool:
    return cell[0] >= m.height // 2 and cell[1] < m.width // 2


def check(
    role: int,
    m: Measures,
    map1: Measures | None = None,
    map2: Measures | None = None,
) -> tuple[Verdict, ...]:
    """Verdicts on C0-C6 for a map playing the paper's Map ``role`` (1, 2 or 3).

    ``map1`` and ``map2`` are the measures of the maps the comparisons are made
    against (the canonical Maps 1 and 2); where the one a comparison needs is
    None, that part is left out and the detail says so. A criterion that does
    not concern the role (C3 and C4 for Map 3, C5 and C6 for Maps 1 and 2) has
    ``holds=None``.
    """
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    out: list[Verdict] = []
    start, goal = START_GOAL[role]
    out.append(
        Verdict(
            "C0",
            m.start == start and m.goal == goal,
            f"start {m.start}, goal {m.goal}; Map {role} needs start {start}, goal {goal}",
        )
    )
    best = PAPER_BEST[role]
    size_ok = (m.height, m.width) == SIZE
    out.append(
        Verdict(
            "C1",
            size_ok and m.shortest <= best,
            f"{m.height}x{m.width} (needs 16x16); shortest path {m.shortest} <= {best}",
        )
    )

    if role == 3:
        ok = m.lower_left_ratio >= 2.0
        out.append(
            Verdict(
                "C2",
                ok,
                f"lower-left density {m.quadrants['lower_left']:.3f} = "
                f"{m.lower_left_ratio:.2f} x the rest's (needs >= 2)",
            )
        )
    else:
        lo, hi = (0.25, 0.35) if role == 1 else (0.10, 0.18)
        ok = lo <= m.density <= hi
        detail = f"density {m.density:.3f} in [{lo}, {hi}]"
        other = map2 if role == 1 else map1
        if other is None:
            detail += "; 1.7x comparison not made"
        else:
            dense, sparse = (m.density, other.density) if role == 1 else (other.density, m.density)
            ok = ok and dense >= 1.7 * sparse
            detail += f"; Map 1 / Map 2 density {dense / sparse if sparse else float('inf'):.2f} (needs >= 1.7)"
        out.append(Verdict("C2", ok, detail))

    if role == 3:
        out.append(Verdict("C3", None, "Maps 1 and 2 only"))
        out.append(Verdict("C4", None, "Maps 1 and 2 only"))
    else:
        out.append(
            Verdict(
                "C3",
                m.routes >= 2 and m.start_free_neighbours >= 3,
                f"{m.routes} vertex-disjoint routes (needs >= 2); "
                f"{m.start_free_neighbours} start free neighbours (needs >= 3)",
            )
        )
        ok = m.myopic_success >= 0.20
        detail = f"myopic success {m.myopic_success:.3f} (needs >= 0.20)"
        other = map2 if role == 1 else map1
        if other is None:
            detail += "; ratio not compared"
        else:
            s1, s2 = (m, other) if role == 1 else (other, m)
            ratio = s1.myopic_success / s2.myopic_success if s2.myopic_success > 0 else float("inf")
            ok = ok and 0.5 <= ratio <= 2.0
            detail += f"; Map 1 / Map 2 {ratio:.2f} (needs [0.5, 2])"
        out.append(Verdict("C4", ok, detail))

    if role == 3:
        in_ll = _in_lower_left(m, m.descent_end)
        ok = in_ll and m.myopic_success >= 0.01
        detail = (
            f"steepest descent ends at {m.descent_end} ({'inside' if in_ll else 'outside'} the lower left); "
            f"myopic success {m.myopic_success:.3f} (needs >= 0.01"
        )
        if map1 is None or map2 is None:
            detail += "; half of Maps 1 and 2 not compared)"
        else:
            cap = 0.5 * min(map1.myopic_success, map2.myopic_success)
            ok = ok and m.myopic_success <= cap
            detail += f" and <= {cap:.3f})"
        out.append(Verdict("C5", ok, detail))
        out.append(
            Verdict(
                "C6",
                m.lower_left_forced,
                "every route enters the lower left" if m.lower_left_forced else "a route avoids the lower left",
            )
        )
    else:
        out.append(Verdict("C5", None, "Map 3 only"))
        out.append(Verdict("C6", None, "Map 3 only"))
    return tuple(out)


def all_hold(verdicts: tuple[Verdict, ...]) -> bool:
    """True when no verdict is False (those that do not apply are None)."""
    return all(v.holds is not False for v in verdicts)
