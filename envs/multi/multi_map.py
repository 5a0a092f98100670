"""The multi-agent map: one grid, k starts and k goals, and the letters text format.

Letters format: the single-agent format (:mod:`envs.maze_map`: ``.`` free, ``#``
obstacle, ``;`` comment lines, blank lines ignored, rectangular, 4..256 cells a
side) where a capital letter ``A``..``Z`` is an agent's start and the matching
small letter its goal: agent ``A`` walks to ``a``. Every letter present must
appear exactly once, with its partner, and each goal must be reachable from its
start. Agents are ordered alphabetically by letter (``agent_0`` is the first
letter present, not necessarily ``A``)::

    ; two agents crossing
    A...b
    .#.#.
    B...a
    .....

Which format a file is in: a map that holds a small letter, or a capital letter
other than ``S`` and ``G``, is a letters map (so ``S`` there is agent ``S``'s
start). Anything else is a single-agent map (exactly one ``S`` and one ``G``),
on which the multi-agent env draws k starts and goals (:mod:`envs.multi.placement`).
"""

from __future__ import annotations

import hashlib
import string
from dataclasses import dataclass, field

import numpy as np

from perdpp.envs.grid_search import UNREACHABLE, bfs_distances
from perdpp.envs.maze_map import COMMENT, FREE, GOAL, OBSTACLE, START, MazeMap, check_free_cell, frozen_grid, parse_map

STARTS = string.ascii_uppercase
GOALS = string.ascii_lowercase
LETTERS_CHARS = frozenset(FREE + OBSTACLE + STARTS + GOALS)
_VALID_TEXT = "'.' '#' 'A'..'Z' (starts) 'a'..'z' (goals)"


@dataclass(frozen=True, eq=False)
class MultiMap:
    """A rectangular maze with k agents, each with its own start and goal.

    Attributes:
        name: a short label (the map name or file stem; ``<map>+k<k>@<seed>`` for
            placements drawn on a single-agent map).
        grid: bool [H, W], True = obstacle; read-only.
        starts: int64 [k, 2] (row, col) of each agent's start; read-only.
        goals: int64 [k, 2] (row, col) of each agent's goal; read-only.
        labels: one capital letter per agent (the start letter in a letters map,
            ``A``, ``B``, ... otherwise), used by the renderers.
        source: where the map came from, or None.
        placement_seed: the seed the starts and goals were drawn with on a
            single-agent map, or None (a letters map, or a placement drawn by an env).

    All 2k cells are free and distinct; every goal is reachable from its start.
    """

    name: str
    grid: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    labels: tuple[str, ...]
    source: str | None = field(default=None, compare=False)
    placement_seed: int | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        grid = frozen_grid(self.grid)
        starts = np.array(self.starts, dtype=np.int64, copy=True).reshape(-1, 2)
        goals = np.array(self.goals, dtype=np.int64, copy=True).reshape(-1, 2)
        k = starts.shape[0]
        if k < 1 or goals.shape[0] != k:
            raise ValueError(f"need k >= 1 starts and as many goals, got {starts.shape[0]} and {goals.shape[0]}")
        if len(self.labels) != k or len(set(self.labels)) != k:
            raise ValueError(f"need {k} distinct labels, got {self.labels!r}")
        cells = [tuple(int(v) for v in c) for c in np.concatenate([starts, goals])]
        if len(set(cells)) != len(cells):
            raise ValueError("starts and goals must be 2k distinct cells")
        for cell in cells:
            check_free_cell(grid, cell, "cell")
        for i in range(k):
            if bfs_distances(grid, (int(starts[i, 0]), int(starts[i, 1])))[goals[i, 0], goals[i, 1]] == UNREACHABLE:
                raise ValueError(f"agent {self.labels[i]}: goal {tuple(goals[i])} is unreachable from its start")
        for arr in (starts, goals):
            arr.setflags(write=False)
        object.__setattr__(self, "grid", grid)
        object.__setattr__(self, "starts", starts)
        object.__setattr__(self, "goals", goals)
        object.__setattr__(self, "labels", tuple(self.labels))

    @property
    def num_agents(self) -> int:
        """k, the number of agents."""
        return int(self.starts.shape[0])

    @property
    def height(self) -> int:
        """Number of rows."""
        return int(self.grid.shape[0])

    @property
    def width(self) -> int:
        """Number of columns."""
        return int(self.grid.shape[1])

    def agent_maze(self, i: int) -> MazeMap:
        """Agent ``i`` alone on the grid, as a single-agent :class:`envs.MazeMap` (for the oracle)."""
        return MazeMap(
            name=f"{self.name}:{self.labels[i]}",
            grid=self.grid,
            start=(int(self.starts[i, 0]), int(self.starts[i, 1])),
            goal=(int(self.goals[i, 0]), int(self.goals[i, 1])),
            source=self.source,
        )

    def first(self, k: int) -> MultiMap:
        """The map with only its first ``k`` agents (1 <= k <= num_agents)."""
        if not 1 <= k <= self.num_agents:
            raise ValueError(f"k must be in 1..{self.num_agents} for map {self.name!r}, got {k}")
        if k == self.num_agents:
            return self
        return MultiMap(
            self.name, self.grid, self.starts[:k], self.goals[:k], self.labels[:k], self.source, self.placement_seed
        )

    def to_text(self) -> str:
        """The map in the letters format (no comments), newline-terminated."""
        chars = np.where(self.grid, OBSTACLE, FREE).astype("<U1")
        for i, label in enumerate(self.labels):
            chars[tuple(self.starts[i])] = label
            chars[tuple(self.goals[i])] = label.lower()
        return "".join("".join(row) + "\n" for row in chars)

    def digest(self) -> str:
        """sha256 hex digest of :meth:`to_text`: identifies grid, starts and goals."""
        return hashlib.sha256(self.to_text().encode("ascii")).hexdigest()

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MultiMap):
            return NotImplemented
        return self.name == other.name and self.labels == other.labels and self.to_text() == other.to_text()

    def __hash__(self) -> int:
        return hash((self.name, self.digest()))


def grid_rows(text: str) -> list[tuple[int, str]]:
    """(1-based line number, row) of every grid row: the rule of :func:`envs.parse_map`."""
    rows = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.rstrip()
        if line and not line.startswith(COMMENT):
            rows.append((lineno, line))
    return rows


def is_letters_map(text: str) -> bool:
    """True if ``text`` is in the letters format (a small letter, or a capital other than S and G)."""
    for _, row in grid_rows(text):
        for ch in row:
            if ch in GOALS or (ch in STARTS and ch not in (START, GOAL)):
                return True
    return False


def _where(source: str, line: int, col: int | None = None) -> str:
    return f"{source}:{line}" + (f":{col}" if col is not None else "")


def parse_multi_map(text: str, source: str = "<string>", name: str | None = None) -> MultiMap:
    """Parse the letters format.

    Raises:
        ValueError: ``"<source>:<line>:<col>: <what is wrong>"`` for an unknown
            character, a letter that appears twice, a start without its goal or
            a goal without its start, a goal unreachable from its start, no
            letters at all; and every error of :func:`envs.parse_map` (empty
            file, ragged rows, a side outside 4..256).
    """
    rows = grid_rows(text)
    seen: dict[str, tuple[int, int, int, int]] = {}  # letter -> (row, col, line, column)
    for r, (lineno, row) in enumerate(rows):
        for c, ch in enumerate(row):
            if ch not in LETTERS_CHARS:
                raise ValueError(f"{_where(source, lineno, c + 1)}: unknown character {ch!r} (valid: {_VALID_TEXT})")
            if ch in (FREE, OBSTACLE):
                continue
            if ch in seen:
                _, _, l0, c0 = seen[ch]
                kind = "start" if ch in STARTS else "goal"
                raise ValueError(
                    f"{_where(source, lineno, c + 1)}: {kind} {ch!r} appears twice (first at line {l0}, column {c0})"
                )
            seen[ch] = (r, c, lineno, c + 1)
    for ch, (_, _, lineno, col) in sorted(seen.items(), key=lambda kv: (kv[1][2], kv[1][3])):
        partner = ch.lower() if ch in STARTS else ch.upper()
        if partner not in seen:
            if ch in STARTS:
                raise ValueError(f"{_where(source, lineno, col)}: start {ch!r} has no goal {partner!r}")
            raise ValueError(f"{_where(source, lineno, col)}: goal {ch!r} has no start {partner!r}")
    labels = sorted(ch for ch in seen if ch in STARTS)
    if not labels:
        raise ValueError(f"{source}: no agents: a letters map needs at least one start 'A'..'Z' and its goal")

    # Structure (empty, ragged, size) and the first agent's reachability by the
    # single-agent parser: the first pair becomes S/G, the other letters free.
    first = labels[0]
    swap = {first: START, first.lower(): GOAL}
    body = [(lineno, "".join(swap.get(ch, FREE if ch.isalpha() else ch) for ch in row)) for lineno, row in rows]
    by_line = dict(body)
    single_text = "\n".join(by_line.get(i, raw) for i, raw in enumerate(text.splitlines(), start=1))
    base = parse_map(single_text, source=source, name=name)

    starts = np.array([seen[ch][:2] for ch in labels], dtype=np.int64)
    goals = np.array([seen[ch.lower()][:2] for ch in labels], dtype=np.int64)
    for i, ch in enumerate(labels):
        dist = bfs_distances(base.grid, (int(starts[i, 0]), int(starts[i, 1])))
        if dist[goals[i, 0], goals[i, 1]] == UNREACHABLE:
            _, _, lineno, col = seen[ch.lower()]
            raise ValueError(
                f"{_where(source, lineno, col)}: goal {ch.lower()!r} {tuple(int(v) for v in goals[i])} "
                f"(row, col) is unreachable from start {ch!r} {tuple(int(v) for v in starts[i])}"
            )
    return MultiMap(name=base.name, grid=base.grid, starts=starts, goals=goals, labels=tuple(labels), source=source)
