"""Deterministic generator of solvable mazes.

Every random draw comes from one ``np.random.Generator(np.random.PCG64(seed))``
in a fixed order over index arrays (no set or dict iteration), so the same
arguments give the same map on any machine and numpy version that keeps PCG64's
stream (numpy guarantees that for ``permutation``/``integers`` on a fixed
bit generator).

Start is the top-left cell (0, 0), goal the bottom-right cell (H-1, W-1),
unless given. Layouts:

``uniform``
    exactly ``round(density * H * W)`` obstacles on cells drawn uniformly
    without replacement (start and goal excluded). Redrawn, from the same
    stream, until the goal is reachable.
``rooms``
    recursive division into rooms (each side at least 4 cells) by one-cell walls,
    each wall with one doorway; then random clutter on the remaining cells,
    doorways excluded, until the obstacle fraction reaches ``density`` (if the
    walls alone exceed it, no clutter is added and the density is the walls').
    The clutter is redrawn until the goal is reachable.
"""

from __future__ import annotations

import numpy as np

from perdpp.envs.grid_search import UNREACHABLE, bfs_distances
from perdpp.envs.maze_map import MAX_SIDE, MIN_SIDE, MazeMap

LAYOUTS: tuple[str, ...] = ("uniform", "rooms")

#: Redraws before giving up; at densities where mazes are usually solvable
#: (below ~0.45) a handful suffice.
MAX_ATTEMPTS = 1000

_MIN_ROOM = 4


def _check_args(height: int, width: int, density: float, seed: int, layout: str) -> None:
    for label, side in (("height", height), ("width", width)):
        if not isinstance(side, (int, np.integer)) or not (MIN_SIDE <= side <= MAX_SIDE):
            raise ValueError(f"{label} must be an integer in {MIN_SIDE}..{MAX_SIDE}, got {side!r}")
    if not (0.0 <= float(density) < 1.0):
        raise ValueError(f"density must be in [0, 1), got {density!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if layout not in LAYOUTS:
        raise ValueError(f"unknown layout {layout!r}; valid layouts: {', '.join(LAYOUTS)}")


def _divide(
    walls: np.ndarray,
    doors: np.ndarray,
    rng: np.random.Generator,
    r0: int,
    c0: int,
    r1: int,
    c1: int,
) -> None:
    """Split the chamber rows r0..r1, cols c0..c1 (inclusive) by a wall, recursively."""
    h, w = r1 - r0 + 1, c1 - c0 + 1
    can_h = h >= 2 * _MIN_ROOM + 1
    can_v = w >= 2 * _MIN_ROOM + 1
    if not (can_h or can_v):
        return
    if can_h and can_v:
        horizontal = h > w or (h == w and bool(rng.integers(2)))
    else:
        horizontal = can_h
    if horizontal:
        wr = int(rng.integers(r0 + _MIN_ROOM, r1 - _MIN_ROOM + 1))
        door = int(rng.integers(c0, c1 + 1))
        walls[wr, c0 : c1 + 1] = True
        walls[wr, door] = False
        doors[wr, door] = True
        _divide(walls, doors, rng, r0, c0, wr - 1, c1)
        _divide(walls, doors, rng, wr + 1, c0, r1, c1)
    else:
        wc = int(rng.integers(c0 + _MIN_ROOM, c1 - _MIN_ROOM + 1))
        door = int(rng.integers(r0, r1 + 1))
        walls[r0 : r1 + 1, wc] = True
        walls[door, wc] = False
        doors[door, wc] = True
        _divide(walls, doors, rng, r0, c0, r1, wc - 1)
        _divide(walls, doors, rng, r0, wc + 1, r1, c1)
    # A child wall may end on a parent's doorway; keep every doorway open.
    walls[doors] = False


def generate(
    height: int,
    width: int,
    density: float,
    seed: int,
    layout: str = "uniform",
    *,
    start: tuple[int, int] | None = None,
    goal: tuple[int, int] | None = None,
) -> MazeMap:
    """A solvable ``height`` x ``width`` maze, the same for the same arguments.

    Args:
        height, width: grid size in cells, each 4..256.
        density: target fraction of all cells that are obstacles, in [0, 1).
        seed: non-negative integer seeding PCG64.
        layout: ``"uniform"`` or ``"rooms"`` (see the module docstring).
        start, goal: (row, col) cells kept free; default (0, 0) and (H-1, W-1).

    Returns:
        A :class:`MazeMap` named ``"<layout>-<H>x<W>-d<density>-s<seed>"``.

    Raises:
        ValueError: an argument out of range, or no solvable maze found in
            ``MAX_ATTEMPTS`` draws (density too high).
    """
    _check_args(height, width, density, seed, layout)
    height, width, seed = int(height), int(width), int(seed)
    rng = np.random.Generator(np.random.PCG64(seed))
    corners = (0, 0), (height - 1, width - 1)
    start = corners[0] if start is None else (int(start[0]), int(start[1]))
    goal = corners[1] if goal is None else (int(goal[0]), int(goal[1]))
    for label, cell in (("start", start), ("goal", goal)):
        if not (0 <= cell[0] < height and 0 <= cell[1] < width):
            raise ValueError(f"{label} {cell} is outside the {height}x{width} grid")
    if start == goal:
        raise ValueError("start and goal are the same cell")

    base = np.zeros((height, width), dtype=bool)
    protected = np.zeros((height, width), dtype=bool)
    if layout == "rooms":
        _divide(base, protected, rng, 0, 0, height - 1, width - 1)
    base[start] = base[goal] = False  # a wall never covers a corner; a given start or goal may need it cleared
    protected[start] = protected[goal] = True

    target = int(round(float(density) * height * width))
    candidates = np.flatnonzero(~(base | protected).ravel())  # ascending: order is fixed
    n_extra = min(max(target - int(base.sum()), 0), candidates.size)
    for _ in range(MAX_ATTEMPTS):
        grid = base.copy()
        if n_extra:
            chosen = rng.permutation(candidates)[:n_extra]
            grid.ravel()[chosen] = True
        if bfs_distances(grid, start)[goal] != UNREACHABLE:
            name = f"{layout}-{height}x{width}-d{float(density):g}-s{seed}"
            placed = "" if (start, goal) == corners else f", start={start}, goal={goal}"
            source = (
                f"generate(height={height}, width={width}, density={float(density)!r}, "
                f"seed={seed}, layout={layout!r}{placed})"
            )
            return MazeMap(name=name, grid=grid, start=start, goal=goal, source=source)
    raise ValueError(
        f"no solvable {height}x{width} {layout} maze at density {density} in "
        f"{MAX_ATTEMPTS} draws (seed {seed}); lower the density"
    )
