"""The page model: an experiment's runs grouped into rows per map, as sections read them.

A :class:`Row` is the runs of one (label, variant) on one map; a :class:`Page`
is everything one experiment's page is built from. Runs are split by task kind
(``env.kind``): single-agent runs make the rows, multi-agent runs are kept in
``Page.multi`` for the multi-agent sections and Gymnasium-task runs in ``Page.gym``
for theirs.

A metric is read by name through :meth:`Row.values`; a name that is not a field
of a run's result raises :class:`UnknownMetric`, so a renamed field fails loudly
instead of turning into ``n/a``. A known field that an older stored run lacks
reads as NaN.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from perdpp.agents.result import RunResult
from perdpp.bench.grid import preset_page
from perdpp.bench.leaderboard.page_spec import PageSpec, of_experiment
from perdpp.bench.store import Store

#: The single-agent metrics a row can be asked for: the result's fields and the held-out
#: score the bench runner adds (:mod:`perdpp.bench.executors.runner`).
METRICS: frozenset[str] = frozenset({f.name for f in dataclasses.fields(RunResult)} | {"heldout_success"})

#: The task kind of a run without an ``env.kind`` key.
DEFAULT_KIND = "single"


class UnknownMetric(LookupError):
    """A section asked for a metric that results do not have (our bug, not the user's)."""


def task_kind(run: dict[str, Any]) -> str:
    """The run's task kind (``env.kind``)."""
    return str(run["config"].get("env.kind") or DEFAULT_KIND)


@dataclass
class Row:
    """The runs of one (label, variant) on one map."""

    label: str
    variant: str
    map: str
    runs: list[dict[str, Any]] = field(default_factory=list)

    @property
    def name(self) -> str:
        return f"{self.label} [{self.variant}]" if self.variant else self.label

    @property
    def seeds(self) -> list[int]:
        return [int(r["seed"]) for r in self.runs]

    def values(self, key: str) -> np.ndarray:
        """One result field per run as floats (None, or absent from an older run: NaN).

        Raises :class:`UnknownMetric` when ``key`` is not one of :data:`METRICS`.
        """
        if key not in METRICS:
            raise UnknownMetric(f"unknown metric {key!r} (results have: {', '.join(sorted(METRICS))})")
        return np.array([np.nan if r["result"].get(key) is None else float(r["result"][key]) for r in self.runs])

    def config(self, key: str) -> Any:
        return self.runs[0]["config"].get(key)


def split_name(name: str) -> tuple[str, str]:
    """A row name into label and variant: ``"pded [v]"`` -> ``("pded", "v")``; ``"pded"`` -> ``("pded", "")``."""
    label, sep, rest = name.partition(" [")
    return label, rest[:-1] if sep else ""


@dataclass
class Page:
    """Everything one experiment's page is built from."""

    name: str
    meta: dict[str, Any]
    runs: list[dict[str, Any]]  # single-agent runs
    maps: list[str]
    rows: dict[str, list[Row]]  # map -> rows in first-seen order
    reps: int
    multi: list[dict[str, Any]] = field(default_factory=list)  # multi-agent runs (env.kind=multi)
    gym: list[dict[str, Any]] = field(default_factory=list)  # Gymnasium-task runs (env.kind=gym)
    source: str = ""  # the store, as the header names it
    declared: PageSpec = field(default_factory=PageSpec)  # its sections and comparisons (bench.leaderboard.page_spec)

    @property
    def all_runs(self) -> list[dict[str, Any]]:
        """Every run of the page, of every task kind (the header's provenance covers them all)."""
        return self.runs + self.multi + self.gym

    def row(self, map_name: str, name: str) -> Row | None:
        return next((r for r in self.rows.get(map_name, []) if r.name == name), None)

    def row_names(self) -> list[str]:
        return list(dict.fromkeys(r.name for rows in self.rows.values() for r in rows))

    def matrix(self, name: str, key: str, maps: Sequence[str]) -> np.ndarray | None:
        """(seeds, maps) values of one row name, or None if a map lacks the row or seed counts differ."""
        cols = []
        for m in maps:
            row = self.row(m, name)
            if row is None:
                return None
            cols.append(row.values(key))
        if len({len(c) for c in cols}) != 1:
            return None
        return np.stack(cols, axis=1)


@dataclass(frozen=True)
class FigureDir:
    """Where a page's figures go (``path``) and how the page links them (``rel``, relative to the page)."""

    path: Path
    rel: str

    def file(self, name: str) -> Path:
        return self.path / name

    def link(self, alt: str, file: Path) -> list[str]:
        """The markdown lines that show ``file`` on the page."""
        return [f"![{alt}]({self.rel}/{file.name})", ""]


def build_page(name: str, meta: dict[str, Any], everything: list[dict[str, Any]], reps: int, source: str = "") -> Page:
    """Group runs (in grid order) into rows per map, keeping the grid's order."""
    multi = [r for r in everything if task_kind(r) == "multi"]
    gym = [r for r in everything if task_kind(r) == "gym"]
    runs = [r for r in everything if task_kind(r) not in ("multi", "gym")]
    rows: dict[str, dict[tuple[str, str], Row]] = {}
    for r in runs:
        key = (r["label"], r["variant"])
        rows.setdefault(r["map"], {}).setdefault(key, Row(r["label"], r["variant"], r["map"])).runs.append(r)
    first: dict[tuple[str, str], int] = {}
    for r in runs:
        first.setdefault((r["label"], r["variant"]), len(first))
    ordered = {}
    for m, by_key in rows.items():
        for row in by_key.values():
            row.runs.sort(key=lambda r: r["seed"])
        ordered[m] = sorted(by_key.values(), key=lambda row: first[(row.label, row.variant)])
    declared = of_experiment(meta, preset_page)
    return Page(name, meta, runs, list(rows), ordered, reps, multi=multi, gym=gym, source=source, declared=declared)


def collect(store: Store, experiment: dict[str, Any], reps: int, source: str = "") -> Page:
    """The page of one experiment of ``store`` (``experiment``: its row from ``store.experiments()``)."""
    return build_page(experiment["name"], experiment, store.runs(experiment["name"]), reps, source or str(store.path))
