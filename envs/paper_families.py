"""The paper's maps as families of seeded draws that meet the criteria C0-C6.

The rule (``envs/maps/README.md``, fixed before any map was drawn):

* ``paper1`` draws: :func:`envs.generate` at density 0.30 (77 obstacles),
  start (1, 1), goal (14, 14); ``paper2``: density 0.15 (38 obstacles), start
  (0, 0), goal (15, 15); ``paper3``: :func:`draw_trap`, a template with random
  variation. Seeds 0, 1, 2, ...
* Canonical Map 1: the lowest-seed ``paper1`` draw meeting every Map 1
  criterion that needs no other map. Canonical Map 2: the lowest-seed
  ``paper2`` draw meeting every Map 2 criterion, compared with Map 1.
  Canonical Map 3: likewise, compared with Maps 1 and 2.
* Members of ``paperN``: the draws meeting every Map N criterion (compared
  with the canonical Maps 1 and 2), in seed order; ``paperN@k`` is the k-th,
  0-based, so ``paperN@0`` is the canonical map.

The canonical maps are also stored as ``envs/maps/map{1,2,3}-v1.txt`` (the
names ``map1``..``map3``); a test checks that the files are these draws.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from perdpp.envs import criteria
from perdpp.envs.generator import generate
from perdpp.envs.grid_search import UNREACHABLE, bfs_distances
from perdpp.envs.maze_map import MazeMap

#: Members a family offers: ``paperN@0`` .. ``paperN@999``.
MAX_MEMBERS = 1000
#: Seeds tried before the rule is declared to have no (more) members.
MAX_SEED = 100_000

_TRAP_WALL_ROW = 8  # row 8, columns 8-15: no way from the upper half into the lower right
_TRAP_WALL_COL = 8  # column 8 from row 9 down 2-4 cells: the lower right is entered under it
_TRAP_LOWER_LEFT = (12, 20)  # random obstacles in the lower-left quadrant (inclusive)
_TRAP_REST = (4, 10)  # random obstacles in the other quadrants (inclusive)
_MAX_REDRAWS = 1000


def draw_trap(seed: int) -> MazeMap:
    """The ``paper3`` draw for ``seed``: Map 3's template with random variation.

    16x16, start (1, 1), goal (14, 14). Fixed: a wall on row 8, columns 8-15.
    Random, from one PCG64 stream in this order: the length L in 2..4 of a wall
    on column 8 from row 9 (rows 9..8+L), the count of lower-left obstacles in
    12..20 and of other obstacles in 4..10, then the cells, uniformly without
    replacement among the free cells of each region (start and goal excluded).
    The cells are redrawn from the same stream until the goal is reachable.
    """
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    rng = np.random.Generator(np.random.PCG64(int(seed)))
    start, goal = criteria.START_GOAL[3]
    base = np.zeros(criteria.SIZE, dtype=bool)
    base[_TRAP_WALL_ROW, _TRAP_WALL_COL:] = True
    length = int(rng.integers(2, 5))
    base[_TRAP_WALL_ROW + 1 : _TRAP_WALL_ROW + 1 + length, _TRAP_WALL_COL] = True
    n_ll = int(rng.integers(_TRAP_LOWER_LEFT[0], _TRAP_LOWER_LEFT[1] + 1))
    n_rest = int(rng.integers(_TRAP_REST[0], _TRAP_REST[1] + 1))
    open_cells = ~base
    open_cells[start] = open_cells[goal] = False
    ll = criteria.quadrant_masks(*criteria.SIZE)["lower_left"]
    ll_cells = np.flatnonzero((open_cells & ll).ravel())  # ascending: the order is fixed
    rest_cells = np.flatnonzero((open_cells & ~ll).ravel())
    for _ in range(_MAX_REDRAWS):
        grid = base.copy()
        grid.ravel()[rng.permutation(ll_cells)[:n_ll]] = True
        grid.ravel()[rng.permutation(rest_cells)[:n_rest]] = True
        if bfs_distances(grid, start)[goal] != UNREACHABLE:
            return MazeMap(
                name=f"trap-16x16-s{seed}", grid=grid, start=start, goal=goal, source=f"draw_trap(seed={int(seed)})"
            )
    raise ValueError(f"no solvable trap map for seed {seed} in {_MAX_REDRAWS} draws")  # pragma: no cover


def draw(role: int, seed: int) -> MazeMap:
    """The ``paper<role>`` draw for ``seed`` (not yet tested against the criteria)."""
    if role == 3:
        return draw_trap(seed)
    start, goal = criteria.START_GOAL[role]
    density = 0.30 if role == 1 else 0.15
    return generate(16, 16, density, seed, "uniform", start=start, goal=goal)


@functools.cache
def _draw_measures(role: int, seed: int) -> criteria.Measures:
    return criteria.measure(draw(role, seed))


def _passes(role: int, seed: int, map1: criteria.Measures | None, map2: criteria.Measures | None) -> bool:
    return criteria.all_hold(criteria.check(role, _draw_measures(role, seed), map1, map2))


@functools.cache
def canonical_seed(role: int) -> int:
    """The draw seed of canonical Map ``role``, found by the rule (a scan over seeds)."""
    refs = canonical_references(role)
    for seed in range(MAX_SEED):
        if _passes(role, seed, *refs):
            return seed
    raise RuntimeError(f"no paper{role} draw meets the criteria in seeds 0..{MAX_SEED - 1}")  # pragma: no cover


def canonical_references(role: int) -> tuple[criteria.Measures | None, criteria.Measures | None]:
    """(map1, map2) measures the rule compares canonical Map ``role`` with: none for Map 1."""
    if role == 1:
        return None, None
    map1 = _draw_measures(1, canonical_seed(1))
    map2 = None if role == 2 else _draw_measures(2, canonical_seed(2))
    return map1, map2


@functools.cache
def canonical_measures() -> tuple[criteria.Measures, criteria.Measures]:
    """Measures of the canonical Maps 1 and 2: what every family member is compared with."""
    return _draw_measures(1, canonical_seed(1)), _draw_measures(2, canonical_seed(2))


@dataclass(frozen=True)
class PaperFamily:
    """``paper1``..``paper3``: the draws for one paper map that meet all its criteria, in seed order.

    Attributes:
        name: registry key; members are ``"<name>@<k>"``, k the 0-based member index.
        role: the paper map (1, 2, 3) whose criteria the members meet.
        description: one line for listings.
    """

    name: str
    role: int
    description: str

    def member(self, index: int) -> MazeMap:
        """The ``index``-th member (0-based), named ``name@index``; its source names the draw seed."""
        seed = self.draw_seed(index)
        maze = draw(self.role, seed)
        return MazeMap(
            name=f"{self.name}@{index}",
            grid=maze.grid,
            start=maze.start,
            goal=maze.goal,
            source=f"{self.name} member {index}: {maze.source}",
        )

    def draw_seed(self, index: int) -> int:
        """The draw seed of the ``index``-th member."""
        if not isinstance(index, (int, np.integer)) or not 0 <= index < MAX_MEMBERS:
            raise ValueError(f"{self.name}: member index must be an integer in 0..{MAX_MEMBERS - 1}, got {index!r}")
        seeds = _member_seeds(self.role)
        map1, map2 = canonical_measures()
        seed = seeds[-1] + 1 if seeds else 0
        while len(seeds) <= index:
            if seed >= MAX_SEED:
                raise ValueError(f"{self.name} has {len(seeds)} members in draw seeds 0..{MAX_SEED - 1}")
            if _passes(self.role, seed, map1, map2):
                seeds.append(seed)
            seed += 1
        return seeds[index]


@functools.cache
def _member_seeds(role: int) -> list[int]:
    return []  # grown in place by PaperFamily.draw_seed


PAPER_FAMILIES: dict[str, PaperFamily] = {
    f.name: f
    for f in (
        PaperFamily("paper1", 1, "Map 1's criteria: random, dense (30%)"),
        PaperFamily("paper2", 2, "Map 2's criteria: random, sparse (15%)"),
        PaperFamily("paper3", 3, "Map 3's criteria: lower-left trap (template)"),
    )
}
