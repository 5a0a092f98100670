"""Writing the pages: one markdown file per experiment with its figures, and the index."""

from __future__ import annotations

import csv
import datetime as _dt
import re
from collections.abc import Sequence
from pathlib import Path

from perdpp.bench import revision, stats
from perdpp.bench.grid import preset_page
from perdpp.bench.leaderboard import DEFAULT_OUT, elastic_rule, sections
from perdpp.bench.leaderboard.data import DATA_DIR, write_data
from perdpp.bench.leaderboard.format import slug, table
from perdpp.bench.leaderboard.model import FigureDir, Page, collect
from perdpp.bench.leaderboard.page_spec import PageSpec, of_experiment
from perdpp.bench.leaderboard.sections import reference
from perdpp.bench.store import Store


def section_order(spec: PageSpec) -> list[str]:
    """The sections of a page that declares ``spec``, in order: the header, the declared extra sections,
    then the task kinds' sections (some shown as others, ``replace``)."""
    order = sections.page_order()
    head = len(sections.HEAD)
    return [*order[:head], *spec.sections, *(spec.replace.get(n, n) for n in order[head:])]


def page_sections(page: Page) -> list[str]:
    """The sections of ``page``, in order (:func:`section_order` of what its experiment declares)."""
    return section_order(page.declared)


def render_page(page: Page, out: Path, order: Sequence[str] | None = None) -> Path:
    """Write one experiment's markdown page and its figures under ``out``; returns the page's path.

    ``order``: the page's sections (default :func:`page_sections`).
    """
    fig_dir = out / f"{slug(page.name)}_figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    figs = FigureDir(fig_dir, fig_dir.name)
    lines: list[str] = []
    for name in order or page_sections(page):
        lines += sections.get(name)(page, figs)
    path = out / f"{slug(page.name)}.md"
    path.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")
    return path


def varying_keys(page: Page) -> list[str]:
    """The configuration keys whose values differ between the page's runs (maps and seeds aside), sorted."""
    values: dict[str, set[str]] = {}
    for r in page.all_runs:
        for k, v in r["config"].items():
            values.setdefault(k, set()).add(repr(v))
    return sorted(k for k, vs in values.items() if len(vs) > 1 and k not in ("env.map", "seed"))


_INDEX_ROW = re.compile(r"^\| \[(?P<name>[^\]]+)\]\((?P<page>[^)]+)\) \|(?P<rest>.*)\|$")


def _kept_index_rows(index: Path, in_store: set[str]) -> list[list[str]]:
    """Rows of an existing ``index.md`` for pages still in its folder whose experiments this store lacks.

    A store holds what was run or imported on this machine; the folder holds every committed page. So
    the index keeps listing a page made from another store, as it was listed then.
    """
    if not index.exists():
        return []
    kept = []
    for line in index.read_text(encoding="utf-8").splitlines():
        m = _INDEX_ROW.match(line)
        if m and m["name"] not in in_store and (index.parent / m["page"]).exists():
            kept.append([f"[{m['name']}]({m['page']})", *(c.strip() for c in m["rest"].split(" | "))])
    return kept


#: The page that gathers every reference section's verdicts.
REFERENCE_PAGE = "reference.md"


def _write_reference_data(out: Path, rows: list[list[str]], written_now: set[str]) -> Path:
    """``data/reference.csv``: every seed of the summary's rows, kept as :func:`_write_reference` keeps rows."""
    path = out / DATA_DIR / "reference.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    kept: list[list[str]] = []
    if path.exists():
        with open(path, newline="", encoding="utf-8") as fh:
            old = list(csv.reader(fh))
        if old and tuple(old[0]) == reference.SEED_HEADER:
            kept = [r for r in old[1:] if r and r[0] not in written_now and (out / f"{slug(r[0])}.md").exists()]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(reference.SEED_HEADER)
        w.writerows(kept + rows)
    return path


def _write_reference(out: Path, rows: list[list[str]], written_now: set[str], label: str) -> Path:
    """``reference.md``: the rows an existing file holds for pages still in the folder that were not written now
    (``written_now``: the experiments whose pages this call wrote), then the verdict rows of those pages."""
    path = out / REFERENCE_PAGE
    kept = []
    if path.exists():
        for line in path.read_text(encoding="utf-8").splitlines():
            m = _INDEX_ROW.match(line)
            if m and m["name"] not in written_now and (out / m["page"]).exists():
                kept.append([f"[{m['name']}]({m['page']})", *(c.strip() for c in m["rest"].split(" | "))])
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = reference.summary_intro()
    lines += [
        f"Generated {now} from `{label}` by `perdpp leaderboard`; each linked page names its commits. Every seed's "
        f"score: [`{DATA_DIR}/reference.csv`]({DATA_DIR}/reference.csv).",
        "",
    ]
    lines += table(reference.SUMMARY_HEADER, kept + rows)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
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
    reference_rows: list[list[str]] = []
    reference_seeds: list[list[str]] = []
    chosen = {e["name"] for e in known}
    for exp in store.experiments():
        page_path = out / f"{slug(exp['name'])}.md"
        commits: list[str] = []
        declared = of_experiment(exp, preset_page) if exp["name"] in chosen else PageSpec()
        if declared.layout == "elastic-rule":
            # The elastic study's page: its rules first, its per_dpp follow-ups joined, its data beside it.
            page = elastic_rule.collect(store, exp, reps, label)
            written.append(render_page(page, out, elastic_rule.PAGE_SECTIONS))
            written += write_data(page, out, elastic_rule.KEYS)
            commits = sorted({r["git_commit"][:8] for r in page.all_runs})
        elif exp["name"] in chosen:
            page = collect(store, exp, reps, label)
            written.append(render_page(page, out))
            reference_rows += reference.summary_rows(page, page_path.name)
            reference_seeds += reference.seed_rows(page)
            written += write_data(page, out, varying_keys(page))
            commits = sorted({r["git_commit"][:8] for r in page.all_runs})
        elif not page_path.exists():
            continue  # an experiment with no page here: not linked from this index
        else:
            commits = sorted({r["git_commit"][:8] for r in store.runs(exp["name"])})
        st = status.get(exp["name"])
        index_rows.append(
            [
                f"[{exp['name']}]({page_path.name})",
                (exp.get("description") or "").split(". ")[0],
                f"{st.done}/{st.total}" if st else "-",
                ", ".join(f"`{c}`" for c in commits) or "-",
            ]
        )
    if reference_rows or (out / REFERENCE_PAGE).exists():
        # Rows of pages not written now (another store's, or an experiment not chosen) stay as they are.
        written.append(_write_reference(out, reference_rows, chosen, label))
        written.append(_write_reference_data(out, reference_seeds, chosen))
    index_rows = _kept_index_rows(out / "index.md", {e["name"] for e in store.experiments()}) + index_rows
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    index = [
        "# perdpp-bench leaderboards",
        "",
        f"Generated {now} from `{label}` by `perdpp leaderboard`.",
        f"Results revision of this code: {revision.RESULTS_REVISION} (each page names its runs' revisions).",
        "",
    ]
    if (out / REFERENCE_PAGE).exists():
        link = f"[{REFERENCE_PAGE}]({REFERENCE_PAGE})"
        index += [f"Our DQN against published numbers, every protocol on one page: {link}.", ""]
    index += table(["experiment", "what", "cells done", "commits"], index_rows)
    idx = out / "index.md"
    idx.write_text("\n".join(index) + "\n", encoding="utf-8")
    written.append(idx)
    return written
