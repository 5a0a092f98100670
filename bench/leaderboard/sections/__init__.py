"""The sections of an experiment's page, in page order.

A section is one function ``section(page, figs) -> list[str]`` in its own module
of this package: it reads the :class:`~perdpp.bench.leaderboard.model.Page`,
may draw figures into ``figs``, and returns its markdown lines (none when the
page has nothing for it). The page is :data:`HEAD`'s sections, then each task
kind's sections (:func:`kind_sections`), in order. The task kinds and their
sections are one table, ``perdpp.agents.tasks.TASK_KINDS``: a section is named
by its module there, since ``agents`` may not import ``bench``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from perdpp.bench.leaderboard.model import FigureDir, Page

Section = Callable[[Page, FigureDir], list[str]]

#: The sections every page opens with.
HEAD: tuple[str, ...] = ("header",)


def kind_sections() -> dict[str, tuple[str, ...]]:
    """Each task kind's sections in page order (the single-agent rows, then the multi-agent cells)."""
    from perdpp.agents.tasks import TASK_KINDS  # torch loads with agents: only when a page is made

    return {name: kind.sections for name, kind in TASK_KINDS.items()}


def get(name: str) -> Section:
    """The section function of module ``name``; ``KeyError`` names the sections there are."""
    try:
        return importlib.import_module(f"{__name__}.{name}").section
    except ModuleNotFoundError as exc:
        if exc.name != f"{__name__}.{name}":
            raise
        known = sorted({*HEAD, *(s for names in kind_sections().values() for s in names)})
        raise KeyError(f"no leaderboard section {name!r} (sections: {', '.join(known)})") from None


def page_order() -> list[str]:
    """Every section of a page, in order."""
    return [*HEAD, *(s for names in kind_sections().values() for s in names)]
