"""Drawing the maze: text, RGB arrays (numpy only) and PNG figures (matplotlib Agg).

Kept apart from the dynamics: nothing here changes a state.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import IO

import numpy as np

from perdpp.envs.maze_map import FREE, GOAL, OBSTACLE, START, MazeMap

AGENT = "A"
PATH = "*"

# The paper's Tkinter colours: white free cells, black obstacles, a red agent,
# a yellow goal; the start is marked light green.
_COLOURS = {
    "free": (255, 255, 255),
    "obstacle": (0, 0, 0),
    "start": (170, 220, 170),
    "goal": (240, 200, 0),
    "agent": (220, 30, 30),
    "grid": (200, 200, 200),
}


def _char_grid(maze: MazeMap) -> np.ndarray:
    chars = np.where(maze.grid, OBSTACLE, FREE).astype("<U1")
    chars[maze.start] = START
    chars[maze.goal] = GOAL
    return chars


def render_text(
    maze: MazeMap,
    position: Sequence[int] | None = None,
    path: Sequence[Sequence[int]] | None = None,
) -> str:
    """The map in its text format with ``path`` cells as ``*`` and the agent as ``A``.

    Start and goal keep their letters under a path; the agent overrides all.
    """
    chars = _char_grid(maze)
    for r, c in path or ():
        if chars[r, c] == FREE:
            chars[r, c] = PATH
    if position is not None:
        chars[int(position[0]), int(position[1])] = AGENT
    return "".join("".join(row) + "\n" for row in chars)


def render_ansi(maze: MazeMap, position: Sequence[int]) -> str:
    """Text frame for ``render_mode="ansi"``: the map with the agent as ``A``."""
    return render_text(maze, position)


def render_rgb(maze: MazeMap, position: Sequence[int], cell_px: int = 16) -> np.ndarray:
    """RGB frame for ``render_mode="rgb_array"``.

    Returns:
        uint8 [H * cell_px, W * cell_px, 3]; one-pixel grid lines when
        ``cell_px >= 4``.
    """
    if cell_px < 1:
        raise ValueError(f"cell_px must be >= 1, got {cell_px}")
    cells = np.empty((maze.height, maze.width, 3), dtype=np.uint8)
    cells[:] = _COLOURS["free"]
    cells[maze.grid] = _COLOURS["obstacle"]
    cells[maze.start] = _COLOURS["start"]
    cells[maze.goal] = _COLOURS["goal"]
    cells[int(position[0]), int(position[1])] = _COLOURS["agent"]
    frame = np.repeat(np.repeat(cells, cell_px, axis=0), cell_px, axis=1)
    if cell_px >= 4:
        frame[::cell_px, :, :] = _COLOURS["grid"]
        frame[:, ::cell_px, :] = _COLOURS["grid"]
    return frame


def draw_png(
    maze: MazeMap,
    file: str | os.PathLike[str] | IO[bytes],
    paths: Mapping[str, Sequence[Sequence[int]]] | None = None,
    title: str | None = None,
) -> None:
    """Save a PNG of the grid, start, goal and each path (own colour, legend).

    Args:
        maze: the map.
        file: a path or a binary file object.
        paths: label -> cells (row, col) in order, e.g. ``{"oracle": sol.path}``.
        title: figure title; defaults to the map's name.
    """
    # A bare Figure renders PNG through the Agg canvas: no pyplot, no global
    # backend switch, no display needed.
    from matplotlib.figure import Figure

    size = max(4.0, 0.35 * max(maze.height, maze.width))
    fig = Figure(figsize=(size * maze.width / max(maze.height, maze.width) + 1.5, size))
    ax = fig.add_subplot()
    image = np.where(maze.grid[..., None], 0.0, 1.0) * np.ones(3)
    ax.imshow(image, interpolation="nearest", origin="upper")
    ax.set_xticks(np.arange(-0.5, maze.width, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, maze.height, 1), minor=True)
    ax.grid(which="minor", color="0.8", linewidth=0.5)
    ax.tick_params(which="minor", length=0)
    ax.set_xlabel("column")
    ax.set_ylabel("row")
    colours = ["tab:blue", "tab:orange", "tab:purple", "tab:cyan", "tab:brown", "tab:pink"]
    for k, (label, cells) in enumerate((paths or {}).items()):
        pts = np.asarray(cells, dtype=float).reshape(-1, 2)
        ax.plot(
            pts[:, 1],
            pts[:, 0],
            "-o",
            color=colours[k % len(colours)],
            markersize=3,
            linewidth=2,
            label=f"{label} ({len(pts) - 1} moves)",
        )
    ax.plot(maze.start[1], maze.start[0], "s", color="tab:green", markersize=9, label="start")
    ax.plot(maze.goal[1], maze.goal[0], "*", color="gold", markeredgecolor="k", markersize=14, label="goal")
    ax.set_title(title if title is not None else maze.name)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    fig.tight_layout()
    save_palette_png(fig, file, dpi=100, bbox_inches="tight")  # keep the outside legend


#: Colours of a figure's palette: the grid, paths, text and their anti-aliased edges fit in it.
PALETTE_COLOURS = 64


def save_palette_png(fig: object, file: str | os.PathLike[str] | IO[bytes], **savefig: object) -> None:
    """Write a matplotlib figure as an optimised 8-bit palette PNG (``savefig``'s keywords apply).

    Plots and maps use a few dozen colours, so a palette keeps them as they look at a
    third to a fifth of the size of 32-bit RGBA; PNGs committed with pages and remade
    with them stay small. No time stamp: the same figure gives the same bytes.
    """
    import io

    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", **savefig)  # type: ignore[attr-defined]
    buf.seek(0)
    with Image.open(buf) as im:
        pal = im.convert("RGB").quantize(
            colors=PALETTE_COLOURS, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE
        )
    pal.save(file, format="PNG", optimize=True)
