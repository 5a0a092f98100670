"""The results store: schema guard, claims and leases, one run per cell, --fresh."""

from __future__ import annotations

import hashlib
import sqlite3
import threading
import time
from pathlib import Path

import pytest

from perdpp.bench.store import SCHEMA_VERSION, CellRecord, Provenance, Store, StoreError

PROV = Provenance("0.1.0", "abc123", False, {"numpy": "2"}, {"host": "test"})


def _cells(n: int, h: str = "h" * 64) -> list[CellRecord]:
    return [
        CellRecord(f"{h}:{s}", h, s, "dqn", "uniform", "map1", {"env.map": "map1"}, "dqn+uniform") for s in range(n)
    ]


def _result(seed: int) -> dict:
    return {
        "seed": seed,
        "map_digest": "d" * 8,
        "final_success": 0.5 + seed / 100,
        "convergence_epoch": 3,
        "curve": [
            {"epoch": e, "success_rate": e / 4, "mean_return": 1.0, "episodes": 5, "extra_key": e} for e in range(4)
        ],
    }


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_claim_commit_and_resume_counts(tmp_path: Path) -> None:
    st = Store(tmp_path / "s.db")
    cells = _cells(3)
    st.register_experiment("e", cells, source="test")
    keys = [c.cell_key for c in cells]
    got = st.claim("w1", keys)
    assert got == keys
    assert st.claim("w2", keys) == []  # live leases block another owner
    assert st.commit_result("w1", keys[0], _result(0), PROV, group_seeds=[0, 1, 2])
    [status] = st.status()
    assert (status.done, status.running, status.total) == (1, 2, 3)
    runs = st.runs("e")
    assert len(runs) == 1 and runs[0]["seed"] == 0 and runs[0]["git_commit"] == "abc123"
    assert runs[0]["result"]["curve"][2]["success_rate"] == 0.5
    # Registering again (a rerun) keeps state: done stays done.
    st.register_experiment("e", cells, source="test")
    assert st.cell_states(keys)[keys[0]] == "done"
    assert st.claim("w3", keys[:1]) == []


def test_commit_twice_stores_once(tmp_path: Path) -> None:
    st = Store(tmp_path / "s.db")
    cells = _cells(1)
    st.register_experiment("e", cells, source="test")
    key = cells[0].cell_key
    st.claim("w1", [key], lease_s=0.0)
    time.sleep(0.01)
    assert st.claim("w2", [key]) == [key]  # expired lease taken over
    assert st.commit_result("w2", key, _result(0), PROV)
    assert not st.commit_result("w1", key, _result(0), PROV)  # the loser stores nothing
    assert st.count_runs(key) == 1
    con = sqlite3.connect(tmp_path / "s.db")
    assert con.execute("SELECT COUNT(*) FROM epochs").fetchone()[0] == 4
    assert con.execute("SELECT COUNT(*) FROM finals").fetchone()[0] == 1


def test_renew_keeps_lease_and_release_frees(tmp_path: Path) -> None:
    st = Store(tmp_path / "s.db")
    cells = _cells(2)
    st.register_experiment("e", cells, source="test")
    keys = [c.cell_key for c in cells]
    st.claim("w1", keys, lease_s=0.2)
    assert st.renew("w1", keys, lease_s=30.0, progress=0.25) == 2
    assert st.running_progress(keys) == 0.5  # two running cells, a quarter each
    assert st.renew("w1", keys, lease_s=30.0) == 2  # no progress given: kept
    assert st.running_progress(keys) == 0.5
    time.sleep(0.3)
    assert st.claim("w2", keys) == []  # renewed: still held
    assert st.renew("w2", keys) == 0  # not w2's to renew
    st.release("w1", keys[:1], error="boom")
    assert st.claim("w2", keys) == keys[:1]


def test_dead_owner_on_this_host_is_taken_over(tmp_path: Path) -> None:
    import socket
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    dead = f"{socket.gethostname()}:{proc.pid}:deadbeef"
    st = Store(tmp_path / "s.db")
    cells = _cells(1)
    st.register_experiment("e", cells, source="test")
    assert st.claim(dead, [cells[0].cell_key], lease_s=3600) == [cells[0].cell_key]
    assert st.claim("other-host:1:x", [cells[0].cell_key]) == [cells[0].cell_key]


def test_concurrent_claimers_never_share_a_cell(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    Store(path).register_experiment("e", _cells(40), source="test")
    keys = [c.cell_key for c in _cells(40)]
    taken: dict[str, list[str]] = {}

    def worker(name: str) -> None:
        st = Store(path)
        mine = []
        for k in keys:
            mine += st.claim(name, [k])
        taken[name] = mine

    threads = [threading.Thread(target=worker, args=(f"w{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    flat = [k for v in taken.values() for k in v]
    assert sorted(flat) == sorted(keys)


def test_fresh_supersedes_old_runs(tmp_path: Path) -> None:
    st = Store(tmp_path / "s.db")
    cells = _cells(2)
    st.register_experiment("e", cells, source="test")
    keys = [c.cell_key for c in cells]
    st.claim("w", keys)
    for i, k in enumerate(keys):
        st.commit_result("w", k, _result(i), PROV)
    st.reset_cells(keys)
    assert st.status()[0].done == 0 and st.runs("e") == []
    assert st.count_runs(live_only=False) == 2
    st.claim("w", keys)
    st.commit_result("w", keys[0], _result(0), PROV)
    assert st.count_runs() == 1


def test_other_schema_version_fails_and_leaves_file_untouched(tmp_path: Path) -> None:
    path = tmp_path / "old.db"
    st = Store(path)
    st.close()
    con = sqlite3.connect(path)
    con.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),))
    con.commit()
    con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    con.close()
    before = _digest(path)
    with pytest.raises(StoreError, match=f"schema version {SCHEMA_VERSION + 1}"):
        Store(path)
    assert _digest(path) == before


def test_non_store_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "junk.db"
    path.write_text("not sqlite at all, just text\n" * 10)
    before = _digest(path)
    with pytest.raises(StoreError, match="not a perdpp results store"):
        Store(path)
    assert _digest(path) == before
    with pytest.raises(StoreError, match="no such results store"):
        Store(tmp_path / "missing.db", create=False)


def test_many_processes_creating_one_store_at_once(tmp_path: Path) -> None:
    import subprocess
    import sys

    path = tmp_path / "race.db"
    code = "import sys; from bench.store import Store; s = Store(sys.argv[1]); print(s.status()); s.close()"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for _ in range(6)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    with Store(path) as st:
        assert st.table_names()[:2] == ["meta", "experiments"]


@pytest.mark.parametrize("name", ["run #2/p.db", "a?mode=memory.db", "file:uri.db", "50% done.db", "sp ace&x=1.db"])
def test_any_legal_file_name_is_a_store(tmp_path: Path, name: str) -> None:
    """Characters a SQLite URI reads (``#``, ``?``, ``%``, ``&``, a ``file:`` prefix) are just characters of the name:
    the store is that file, it reopens for reading, and nothing else appears beside it."""
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    with Store(path) as st:
        st.register_experiment("x", [], source="flags")
    with Store(path, create=False) as st:
        assert [e["name"] for e in st.experiments()] == ["x"]
    left = {p.name for p in path.parent.iterdir()} - {path.name, f"{path.name}-wal", f"{path.name}-shm"}
    assert left == set() and path.is_file()
