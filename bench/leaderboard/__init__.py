"""Leaderboard pages: markdown per experiment plus an index, with PNG figures.

For each experiment in a store, :func:`write_leaderboards` writes
``<out>/<experiment>.md`` and its figures under ``<out>/<experiment>_figures/``.

Layout:

- :mod:`.model`: the page model (:class:`Page`, :class:`Row`; a metric that
  results do not have raises :class:`UnknownMetric`), built from a store;
- :mod:`.format`: how numbers, intervals and tables are spelled;
- :mod:`.paper`: the paper's published numbers, its protocol and the verdict
  rules (:func:`value_verdict`, :func:`ordering_verdict`);
- :mod:`.sections`: one module per section, and the page order
  (``HEAD``, then each task kind's sections from ``agents.tasks.TASK_KINDS``): the header (provenance,
  results revision, configuration), paper vs this suite, per map, probability
  of improvement, swept options, the aggregate over maps, the elastic step, held-out
  generalisation, every seed, and the multi-agent sections;
- :mod:`.multi_tables`: the multi-agent tables, shared with :mod:`.multi_page`,
  the stand-alone ``multi.md`` of ``perdpp leaderboard --multi``;
- :mod:`.curves`: learning-curve bands for the figures; :mod:`.pages`: writing
  pages and the index.

Adding a section is one function: write ``def section(page: Page, figs:
FigureDir) -> list[str]`` in a new module of :mod:`.sections` (return no lines
when the page has nothing for it) and put the module's name where it belongs in
its task kind's ``sections`` (``perdpp.agents.tasks.TASK_KINDS``); its unit test builds a small :class:`Page` with
:func:`model.build_page`, no training needed.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Where ``perdpp leaderboard`` writes unless told otherwise (git-ignored).
DEFAULT_OUT = "results/leaderboards"

# The names below load their modules on first use: the page model reads the result
# types of perdpp.agents (torch), and ``perdpp leaderboard --help`` must not pay for that.
_EXPORTS = {
    "FigureDir": "model",
    "Page": "model",
    "Row": "model",
    "UnknownMetric": "model",
    "build_page": "model",
    "collect": "model",
    "render_page": "pages",
    "write_leaderboards": "pages",
    "ordering_verdict": "paper",
    "value_verdict": "paper",
}

__all__ = ["DEFAULT_OUT", *_EXPORTS]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
