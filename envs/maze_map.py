"""The maze map: an immutable grid with one start and one goal, and its text format.

Text format, one grid row per line::

    ; a comment line (ignored anywhere in the file)
    S..#
    .#..
    ..#G

``.`` free, ``#`` obstacle, ``S`` start (free), ``G`` goal (free). Rows must all
have the same length; each side must be 4..256 cells; exactly one ``S`` and one
``G``; the goal must be reachable from the start under the dynamics' move rule
(8-connected, a diagonal move checks only its destination). Trailing whitespace
on a line is ignored; blank lines are ignored.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from perdpp.envs.grid_search import UNREACHABLE, bfs_distances

MIN_SIDE = 4
MAX_SIDE = 256

FREE = "."
OBSTACLE = "#"
START = "S"
GOAL = "G"
COMMENT = ";"

#: Characters the single-agent loader accepts. The multi-agent format extends
#: this set (letters for several starts and goals) through ``allowed=``.
SINGLE_AGENT_CHARS = frozenset(FREE + OBSTACLE + START + GOAL)


def frozen_grid(grid: np.ndarray) -> np.ndarray:
    """A read-only bool copy of a 2-D obstacle grid (True = obstacle); ``ValueError`` if not 2-D."""
    out = np.array(grid, dtype=bool, copy=True)
    if out.ndim != 2:
        raise ValueError(f"grid must be 2-D, got shape {out.shape}")
    out.setflags(write=False)
    return out


def check_free_cell(grid: np.ndarray, cell: tuple[int, int], what: str) -> None:
    """``ValueError`` naming ``what`` when ``cell`` (row, col) is outside ``grid`` or an obstacle."""
    r, c = cell
    if not (0 <= r < grid.shape[0] and 0 <= c < grid.shape[1]):
        raise ValueError(f"{what} {cell} is outside the {grid.shape} grid")
    if grid[r, c]:
        raise ValueError(f"{what} {cell} is an obstacle")


@dataclass(frozen=True, eq=False)
class MazeMap:
    """A rectangular maze with one start and one goal.

    Attributes:
        name: a short label (the map name, the file stem, or ``family@seed``).
        grid: bool [H, W], True = obstacle; read-only.
        start: (row, col) of the start cell (free).
        goal: (row, col) of the goal cell (free, different from the start).
        source: where the map came from (a file path, ``<string>``, or the
            generator call), or None.
    """

    name: str
    grid: np.ndarray
    start: tuple[int, int]
    goal: tuple[int, int]
    source: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        grid = frozen_grid(self.grid)
        object.__setattr__(self, "grid", grid)
        object.__setattr__(self, "start", (int(self.start[0]), int(self.start[1])))
        object.__setattr__(self, "goal", (int(self.goal[0]), int(self.goal[1])))
        for label, cell in (("start", self.start), ("goal", self.goal)):
            check_free_cell(grid, cell, label)
        if self.start == self.goal:
            raise ValueError("start and goal are the same cell")

    @property
    def height(self) -> int:
        """Number of rows."""
        return int(self.grid.shape[0])

    @property
    def width(self) -> int:
        """Number of columns."""
        return int(self.grid.shape[1])

    @property
    def density(self) -> float:
        """Fraction of all cells that are obstacles."""
        return float(self.grid.mean())

    def to_text(self) -> str:
        """The map in the text format (no comments), newline-terminated."""
        chars = np.where(self.grid, OBSTACLE, FREE).astype("<U1")
        chars[self.start] = START
        chars[self.goal] = GOAL
        return "".join("".join(row) + "\n" for row in chars)

    def digest(self) -> str:
        """sha256 hex digest of :meth:`to_text`: identifies the layout, not the name."""
        return hashlib.sha256(self.to_text().encode("ascii")).hexdigest()

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MazeMap):
            return NotImplemented
        return (
            self.name == other.name
            and self.start == other.start
            and self.goal == other.goal
            and np.array_equal(self.grid, other.grid)
        )

    def __hash__(self) -> int:
        return hash((self.name, self.digest()))

    def __reduce__(self) -> tuple:
        # Rebuild through __init__ so an unpickled grid is read-only again.
        return (MazeMap, (self.name, self.grid, self.start, self.goal, self.source))


def _fail(source: str, line: int | None, col: int | None, what: str) -> ValueError:
    where = source
    if line is not None:
        where += f":{line}"
        if col is not None:
            where += f":{col}"
    return ValueError(f"{where}: {what}")


def parse_map(
    text: str,
    source: str = "<string>",
    name: str | None = None,
    *,
    allowed: frozenset[str] = SINGLE_AGENT_CHARS,
) -> MazeMap:
    """Parse the text map format.

    Args:
        text: the file's contents.
        source: used in error messages (a file path or ``<string>``).
        name: the map's name; defaults to the stem of ``source``.
        allowed: the accepted cell characters (internal extension point).

    Raises:
        ValueError: ``"<source>:<line>:<col>: <what is wrong>"`` (line and
            column are 1-based; column omitted for row-level problems, both for
            whole-file problems) for an empty file, ragged rows, an unknown
            character, no or several ``S``/``G``, a side outside 4..256, or a
            goal unreachable from the start.
    """
    rows: list[tuple[int, str]] = []  # (1-based line number, row text)
    text = text.removeprefix("\ufeff")  # a byte-order mark some editors write is not a cell
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.rstrip()
        if not line or line.startswith(COMMENT):
            continue
        rows.append((lineno, line))
    if not rows:
        raise _fail(source, None, None, "empty map: no grid rows (only blank or ';' comment lines)")

    first_line, first = rows[0]
    width = len(first)
    for lineno, row in rows[1:]:
        if len(row) != width:
            raise _fail(
                source,
                lineno,
                None,
                f"ragged rows: this row has {len(row)} cells, line {first_line} has {width}",
            )
    height = len(rows)
    if not (MIN_SIDE <= height <= MAX_SIDE and MIN_SIDE <= width <= MAX_SIDE):
        raise _fail(
            source,
            None,
            None,
            f"map is {height}x{width}; each side must be {MIN_SIDE}..{MAX_SIDE} cells",
        )

    grid = np.zeros((height, width), dtype=bool)
    starts: list[tuple[int, int, int, int]] = []  # (row, col, line, column)
    goals: list[tuple[int, int, int, int]] = []
    for r, (lineno, row) in enumerate(rows):
        for c, ch in enumerate(row):
            if ch not in allowed:
                valid = " ".join(repr(a) for a in sorted(allowed))
                raise _fail(source, lineno, c + 1, f"unknown character {ch!r} (valid: {valid})")
            if ch == OBSTACLE:
                grid[r, c] = True
            elif ch == START:
                starts.append((r, c, lineno, c + 1))
            elif ch == GOAL:
                goals.append((r, c, lineno, c + 1))

    for label, ch, found in (("start", START, starts), ("goal", GOAL, goals)):
        if not found:
            raise _fail(source, None, None, f"no {label}: the map needs exactly one {ch!r}")
        if len(found) > 1:
            _, _, lineno, col = found[1]
            raise _fail(
                source,
                lineno,
                col,
                f"several {label}s: a second {ch!r} (the first is at line {found[0][2]}, column {found[0][3]})",
            )

    start = (starts[0][0], starts[0][1])
    goal = (goals[0][0], goals[0][1])
    if bfs_distances(grid, start)[goal] == UNREACHABLE:
        raise _fail(
            source,
            goals[0][2],
            goals[0][3],
            f"goal {goal} (row, col) is unreachable from start {start}",
        )
    if name is None:
        name = Path(source).stem if not source.startswith("<") else "maze"
    return MazeMap(name=name, grid=grid, start=start, goal=goal, source=source)
