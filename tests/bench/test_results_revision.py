"""The results revision in the cell key: reruns at a new revision, old runs readable, mixed pages, old stores."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from perdpp.bench import revision
from perdpp.bench.executors.experiment import run_experiment
from perdpp.bench.grid import GridSpec, expand, merge_flags
from perdpp.bench.leaderboard import write_leaderboards
from perdpp.bench.store import Store, cell_key, open_existing

from lb_synthetic import build, paperlike

CODE_REVISION = revision.RESULTS_REVISION  # read before the fixture below pins it


@pytest.fixture(autouse=True)
def _at_revision_1(monkeypatch: pytest.MonkeyPatch) -> None:
    """These tests start from code at revision 1 and bump it themselves, whatever this code's revision is."""
    monkeypatch.setattr(revision, "RESULTS_REVISION", 1)


MAP1_DIGEST = expand(merge_flags(GridSpec(name="d"), runs="dqn:uniform", maps="map1", seeds="0")).cells[0].task_digest


def _score_runner(task, progress) -> list[dict]:
    """A result per seed of map1 without training (the store takes it as it takes a trained one)."""
    return [
        {
            "seed": s,
            "map_digest": MAP1_DIGEST,
            "final_success": 0.5 + s / 100,
            "convergence_epoch": 2,
            "curve": [{"epoch": 1, "success_rate": 0.1}, {"epoch": 2, "success_rate": 0.2}],
        }
        for s in task.seeds
    ]


def _page(store_path: Path, out: Path, name: str) -> str:
    with open_existing(store_path) as st:
        write_leaderboards(st, out, experiments=[name], reps=200)
    return (out / f"{name}.md").read_text()


def _make_old_format(path: Path) -> None:
    """Drop the revision columns: a store in the format without them (every cell of revision 1)."""
    con = sqlite3.connect(path)
    con.executescript(
        "DROP INDEX runs_by_config; ALTER TABLE runs DROP COLUMN revision; ALTER TABLE cells DROP COLUMN revision;"
    )
    con.close()


def _columns(path: Path, table: str) -> set[str]:
    con = sqlite3.connect(path)
    try:
        return {r[1] for r in con.execute(f"PRAGMA table_info({table})")}
    finally:
        con.close()


def test_the_cell_key_carries_the_revision(monkeypatch: pytest.MonkeyPatch) -> None:
    h = "a" * 64
    assert cell_key(h, 3) == cell_key(h, 3, 1) == f"{h}:3"  # revision 1: the keys of a store without revisions
    assert cell_key(h, 3, 2) == f"{h}:3@r2"
    monkeypatch.setattr(revision, "RESULTS_REVISION", 4)
    assert cell_key(h, 3) == f"{h}:3@r4"
    with pytest.raises(ValueError, match="revision must be >= 1"):
        cell_key(h, 3, 0)


def test_every_revision_has_a_changelog_line() -> None:
    assert sorted(revision.CHANGELOG) == list(range(1, CODE_REVISION + 1))
    assert all(line.strip() and "\n" not in line for line in revision.CHANGELOG.values())


def test_bench_reruns_cells_of_an_older_revision_and_keeps_their_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    db = tmp_path / "s.db"
    exp = expand(merge_flags(GridSpec(name="rev"), runs="dqn:uniform", maps="map1", seeds="0-2"))
    first = run_experiment(exp, str(db), runner=_score_runner)
    assert first.ok and first.committed == 3
    assert run_experiment(exp, str(db), runner=_score_runner).committed == 0  # same revision: all done

    monkeypatch.setattr(revision, "RESULTS_REVISION", 2)
    again = run_experiment(exp, str(db), runner=_score_runner)
    assert again.done_before == 0 and again.committed == 3 and again.ok
    with Store(db) as st:
        assert st.count_runs() == 6  # the revision-1 runs are kept
        assert sorted(r["revision"] for r in st.runs()) == [1, 1, 1, 2, 2, 2]
        assert [r["revision"] for r in st.runs("rev")] == [2, 2, 2]
        assert all(r["cell_key"].endswith(f":{r['seed']}@r2") for r in st.runs("rev"))
    page = _page(db, tmp_path / "lb", "rev")
    assert "- **Results revision:** 2\n" in page and "mix" not in page


def test_a_page_built_from_mixed_revisions_says_so(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    db = build(tmp_path / "s.db")
    monkeypatch.setattr(revision, "RESULTS_REVISION", 2)
    left = frozenset((label, m, s) for label in ("dqn+uniform", "pded") for m in ("map1", "map3") for s in (0, 1))
    with Store(db) as st:
        paperlike(st, np.random.default_rng(9), skip=left)  # registered at revision 2, 8 cells not run yet
        status = next(x for x in st.status() if x.name == "paperlike")
    assert (status.done, status.total) == (22, 30)
    page = _page(db, tmp_path / "lb", "paperlike")
    # Every cell shows a run: its own, or for the 8 not yet rerun, revision 1's.
    assert "(30 runs)" in page
    assert "- **Results revision:** 1 (8 runs), 2 (22 runs)" in page
    assert "- **Warning:** these results mix 2 results revisions" in page
    index = (tmp_path / "lb" / "index.md").read_text()
    assert "| 22/30 |" in index  # cells done at this code's revision


def test_a_store_without_revision_columns_reads_as_revision_1_and_is_left_untouched(tmp_path: Path) -> None:
    db = build(tmp_path / "old.db")
    _make_old_format(db)
    before = db.read_bytes()
    page = _page(db, tmp_path / "lb", "paperlike")
    assert "- **Results revision:** 1\n" in page and "(30 runs)" in page
    assert db.read_bytes() == before and "revision" not in _columns(db, "cells")
    with open_existing(db) as st:
        assert {r["revision"] for r in st.runs()} == {1}


def test_a_store_without_revision_columns_gains_them_when_opened_for_writing(tmp_path: Path) -> None:
    db = build(tmp_path / "old.db")
    _make_old_format(db)
    with Store(db) as st:
        runs = st.runs("paperlike")
        assert len(runs) == 30 and {r["revision"] for r in runs} == {1}
    assert "revision" in _columns(db, "cells") and "revision" in _columns(db, "runs")
    exp = expand(merge_flags(GridSpec(name="more"), runs="dqn:uniform", maps="map1", seeds="0-1"))
    assert run_experiment(exp, str(db), runner=_score_runner).ok
    page = _page(db, tmp_path / "lb", "paperlike")
    assert "- **Results revision:** 1\n" in page
