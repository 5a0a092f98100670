"""PNG figures for the leaderboards: learning curves with CI bands, performance
profiles, and greedy paths drawn on the maze.

Figures are drawn on a bare matplotlib ``Figure`` (the Agg canvas): no pyplot
state, no display, safe in worker processes and CI. They are written as 8-bit
palette PNGs (:func:`save_png`), a third to a fifth of the size of RGBA ones.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from perdpp.bench.stats import Profile

_COLOURS = [
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:gray",
    "tab:olive",
    "tab:cyan",
]


@dataclass(frozen=True)
class Band:
    """A curve with its confidence band: x, point estimate, lower and upper ends."""

    x: list[float]
    point: list[float]
    low: list[float]
    high: list[float]


def save_png(fig: object, file: str | os.PathLike[str]) -> None:
    """``fig`` as an optimised palette PNG (``envs.render.save_palette_png``)."""
    from perdpp.envs.render import save_palette_png

    save_palette_png(fig, file)


def _figure(width: float = 7.0, height: float = 4.2):  # noqa: ANN202 - matplotlib types are heavy to import
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    return fig, fig.add_subplot()


def curves_png(
    file: str | os.PathLike[str],
    series: Mapping[str, Band],
    *,
    title: str,
    xlabel: str = "epoch",
    ylabel: str = "success rate",
    ylim: tuple[float, float] | None = (0.0, 1.0),
    note: str = "",
) -> None:
    """One line per label with a shaded confidence band (the paper's Figs 3.5, 3.6, 3.8)."""
    fig, ax = _figure()
    for k, (label, band) in enumerate(series.items()):
        c = _COLOURS[k % len(_COLOURS)]
        ax.plot(band.x, band.point, color=c, label=label, linewidth=1.6)
        ax.fill_between(band.x, band.low, band.high, color=c, alpha=0.2, linewidth=0)
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    if note:
        fig.text(0.01, 0.01, note, fontsize=7, color="0.35")
    fig.tight_layout()
    save_png(fig, file)


def profile_png(
    file: str | os.PathLike[str],
    profiles: Mapping[str, Profile],
    *,
    title: str,
    xlabel: str = "final success rate threshold tau",
) -> None:
    """Performance profiles: share of runs above each threshold, with bands (rliable)."""
    fig, ax = _figure()
    for k, (label, prof) in enumerate(profiles.items()):
        c = _COLOURS[k % len(_COLOURS)]
        ax.step(prof.taus, prof.fraction, where="post", color=c, label=label, linewidth=1.6)
        ax.fill_between(prof.taus, prof.low, prof.high, step="post", color=c, alpha=0.2, linewidth=0)
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of runs with score > tau")
    ax.set_ylim(0.0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save_png(fig, file)


def paths_png(
    maze: object, file: str | os.PathLike[str], paths: Mapping[str, Sequence[Sequence[int]]], *, title: str
) -> None:
    """Greedy paths of each agent and the oracle's optimum on the map (Figs 3.7, 3.9)."""
    from perdpp.envs.render import draw_png

    draw_png(maze, file, paths={k: [tuple(int(x) for x in cell) for cell in v] for k, v in paths.items()}, title=title)


def d_hist_png(
    file: str | os.PathLike[str], hists: Mapping[str, Sequence[float]], *, title: str, max_len: int = 16
) -> None:
    """Share of stored transitions by length d+1, one bar group per label."""
    fig, ax = _figure(width=8.0)
    n = len(hists)
    width = 0.8 / max(1, n)
    xs = np.arange(1, max_len + 1)
    for k, (label, h) in enumerate(hists.items()):
        arr = np.zeros(max_len)
        vals = np.asarray(h, dtype=float)[:max_len]
        arr[: len(vals)] = vals
        ax.bar(xs + (k - (n - 1) / 2) * width, arr, width=width, color=_COLOURS[k % len(_COLOURS)], label=label)
    ax.set_title(title)
    ax.set_xlabel("stored transition length d+1 (env steps)")
    ax.set_ylabel("share of stored transitions")
    ax.set_xticks(xs)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_png(fig, file)
