"""Writing the pages: one markdown file per experiment with its figures, and the index."""

from __future__ import annotations

import datetime as _dt
from collections.abc import Sequence
from pathlib import Path

from perdpp.bench import revision, stats
from perdpp.bench.leaderboard import DEFAULT_OUT, sections
from perdpp.bench.leaderboard.format import slug, table
from perdpp.bench.leaderboard.model import FigureDir, Page, collect
from perdpp.bench.store import Store


#: Sections a named experiment's page shows after the header and before its task kind's sections:
#: the replay crossings name their comparisons before any result.
EXPERIMENT_SECTIONS: dict[str, tuple[str, ...]] = {
    "replay-paper-maps": ("crossing", "profiles", "sampler_diag"),
    "replay-generated": ("crossing", "levelling", "transfer", "profiles", "sampler_diag"),
}


def section_order(name: str) -> list[str]:
    """The sections of experiment ``name``'s page, in order."""
    order = sections.page_order()
    head = len(sections.HEAD)
    return [*order[:head], *EXPERIMENT_SECTIONS.get(name, ()), *order[head:]]


def render_page(page: Page, out: Path) -> Path:
    """Write one experiment's markdown page and its figures under ``out``; returns the page's path."""
    fig_dir = out / f"{slug(page.name)}_figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    figs = FigureDir(fig_dir, fig_dir.name)
    lines: list[str] = []
    for name in section_order(page.name):
        lines += sections.get(name)(page, figs)
    path = out / f"{slug(page.name)}.md"
    path.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")
    return path


def write_leaderboards(
    store: Store,
    out: str | Path = DEFAULT_OUT,
    *,
    experiments: Sequence[str] | None = None,
    reps: int = stats.DEFAULT_REPS,
    store_label: str | None = None,
) -> list[Path]:
    """Write a page per experiment (all, or those named) and ``index.md``; returns the files written.

    An experiment named but not in the store is a ``ValueError`` naming the ones there are.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    known = store.experiments()
    names = [e["name"] for e in known]
    if experiments:
        missing = [e for e in experiments if e not in names]
        if missing:
            raise ValueError(f"unknown experiment {missing[0]!r} in the store (valid: {', '.join(names) or 'none'})")
        known = [e for e in known if e["name"] in experiments]
    label = store_label or str(store.path)
    status = {s.name: s for s in store.status()}
    written, index_rows = [], []
    chosen = {e["name"] for e in known}
    for exp in store.experiments():
        page_path = out / f"{slug(exp['name'])}.md"
        commits: list[str] = []
        if exp["name"] in chosen:
            page = collect(store, exp, reps, label)
            written.append(render_page(page, out))
            commits = sorted({r["git_commit"][:8] for r in page.all_runs})
        elif not page_path.exists():
            continue  # an experiment with no page here: not linked from this index
        else:
            commits = sorted({r["git_commit"][:8] for r in store.runs(exp["name"])})
        st = status.get(exp["name"])
        index_rows.append([f"[{exp['name']}]({page_path.name})", (exp.get("description") or "").split(". ")[0],
                           f"{st.done}/{st.total}" if st else "-", ", ".join(f"`{c}`" for c in commits) or "-"])
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    index = ["# perdpp-bench leaderboards", "", f"Generated {now} from `{label}` by `perdpp leaderboard`.",
             f"Results revision of this code: {revision.RESULTS_REVISION} (each page names its runs' revisions).", ""]
    index += table(["experiment", "what", "cells done", "commits"], index_rows)
    idx = out / "index.md"
    idx.write_text("\n".join(index) + "\n", encoding="utf-8")
    written.append(idx)
    return written
