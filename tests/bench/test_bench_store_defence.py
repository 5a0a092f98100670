"""Stores that defend themselves: damage found at open, done cells without a run, foreign leases, SIGTERM."""

from __future__ import annotations

import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from perdpp.agents.config import config_hash, from_flat
from perdpp.bench import store as store_mod
from perdpp.bench.grid import task_map
from perdpp.bench.store import INTERRUPTED, CellRecord, Provenance, Store, StoreError, cell_key

REPO = Path(__file__).resolve().parents[2]
PROV = Provenance("0.1.0", "abc123", False, {"numpy": "2"}, {"host": "test"})
CONFIG = {"env.map": "map1"}
H = config_hash(from_flat(CONFIG))
DIGEST = str(task_map(from_flat(CONFIG)).digest())
#: A cell small enough to train in about a second.
TINY = [
    "--runs",
    "dqn",
    "--maps",
    "map1",
    "--quiet",
    "--set",
    "train.epochs=1",
    "--set",
    "train.epoch_steps=100",
    "--set",
    "train.final_window=1",
    "--set",
    "agent.learning_starts=50",
    "--set",
    "env.max_episode_steps=50",
]


def _result(seed: int, epochs: int = 60) -> dict:
    curve = [
        {"epoch": e, "success_rate": e / epochs, "mean_return": 1.0, "episodes": 5, "loss": 0.1 * e, "note": "x" * 40}
        for e in range(epochs)
    ]
    return {"seed": seed, "map_digest": DIGEST, "final_success": 0.5, "convergence_epoch": 1, "curve": curve}


def _store(path: Path, done: int = 6, total: int = 6) -> Path:
    """A store of one experiment ``e``: ``total`` cells, ``done`` finished with 60-epoch curves (many epochs pages)."""
    with Store(path) as st:
        cells = [
            CellRecord(cell_key(H, s), H, s, "dqn", "uniform", "map1", CONFIG, "dqn+uniform") for s in range(total)
        ]
        st.register_experiment("e", cells, source="test")
        for c in cells[:done]:
            st.claim("w", [c.cell_key])
            st.commit_result("w", c.cell_key, _result(c.seed), PROV, group_seeds=[c.seed])
        st._con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    return path


def zero_leaf_page(path: Path, table: str = "epochs") -> int:
    """Zero one leaf page of ``table``'s b-tree (found through the dbstat table); returns its number."""
    con = sqlite3.connect(path)
    size = con.execute("PRAGMA page_size").fetchone()[0]
    leaves = [r[0] for r in con.execute("SELECT pageno FROM dbstat WHERE name = ? AND pagetype = 'leaf'", (table,))]
    con.close()
    assert len(leaves) >= 2, leaves
    page = leaves[len(leaves) // 2]
    with open(path, "r+b") as f:
        f.seek((page - 1) * size)
        f.write(b"\0" * size)
    return page


def _one_line(err: str, *needles: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], (n, err)
    return lines[0]


@pytest.fixture
def damaged(tmp_path: Path) -> Path:
    path = _store(tmp_path / "s.db")
    zero_leaf_page(path)
    return path


READERS = {
    "status": lambda tmp: ["status"],
    "leaderboard": lambda tmp: ["leaderboard", "--out", str(tmp / "out")],
    "export csv": lambda tmp: ["export", "--csv", str(tmp / "out")],
    "export jsonl": lambda tmp: ["export", "--jsonl", str(tmp / "out.jsonl.xz")],
    "bench": lambda tmp: ["bench", *TINY, "--experiment", "e2"],
}


@pytest.mark.parametrize("command", sorted(READERS))
def test_a_zeroed_epochs_page_is_refused_in_one_line(command: str, damaged: Path, tmp_path: Path, capsys, cli) -> None:
    before = damaged.read_bytes()
    code, out, err = cli(*READERS[command](tmp_path), "--store", str(damaged), capsys=capsys)
    assert code == 2, err
    line = _one_line(err, str(damaged), "damaged", "nothing was written", "--salvage", "perdpp import")
    assert "Traceback" not in err and len(line) < 600
    assert damaged.read_bytes() == before
    assert not any(p.name.startswith("out") for p in tmp_path.iterdir())


def test_import_into_a_damaged_store_is_refused(damaged: Path, tmp_path: Path, capsys, cli) -> None:
    good = _store(tmp_path / "good.db")
    copy = tmp_path / "c.jsonl.xz"
    assert cli("export", "--store", str(good), "--jsonl", str(copy), capsys=capsys)[0] == 0
    before = damaged.read_bytes()
    code, _, err = cli("import", str(copy), "--store", str(damaged), capsys=capsys)
    assert code == 2
    _one_line(err, str(damaged), "damaged")
    assert damaged.read_bytes() == before


def test_salvage_then_import_recovers_every_done_cell(damaged: Path, tmp_path: Path, capsys, cli) -> None:
    rescue = tmp_path / "rescue.jsonl.xz"
    code, out, err = cli("export", "--store", str(damaged), "--salvage", "--jsonl", str(rescue), capsys=capsys)
    assert code == 0, err
    new = tmp_path / "new.db"
    code, out, err = cli("import", str(rescue), "--store", str(new), capsys=capsys)
    assert code == 0, err
    code, out, _ = cli("status", "--store", str(new), "--json", capsys=capsys)
    assert json.loads(out)["experiments"][0]["done"] == 6
    with Store(new, create=False) as st:
        assert st.count_runs() == 6
        assert st._con.execute("SELECT COUNT(*) FROM epochs").fetchone()[0] == 6 * 60


def test_salvage_is_for_jsonl_only(damaged: Path, tmp_path: Path, capsys, cli) -> None:
    code, _, err = cli("export", "--store", str(damaged), "--salvage", "--csv", str(tmp_path / "o"), capsys=capsys)
    assert code == 2
    _one_line(err, "--salvage", "--jsonl")


def test_salvage_of_damaged_runs_saves_the_rest_row_by_row(tmp_path: Path, capsys, cli) -> None:
    path = _store(tmp_path / "s.db")
    zero_leaf_page(path, "runs")
    rescue = tmp_path / "r.jsonl.xz"
    code, _, err = cli("export", "--store", str(path), "--salvage", "--jsonl", str(rescue), capsys=capsys)
    assert code == 0, err
    line = _one_line(
        err, "--salvage", "done cell(s) saved", "rows that could not be read: runs ", "earlier perdpp export"
    )
    saved = int(line.split("--salvage: ")[1].split()[0])
    assert 0 < saved < 6
    new = tmp_path / "new.db"
    assert cli("import", str(rescue), "--store", str(new), capsys=capsys)[0] == 0
    with Store(new, create=False) as st:
        assert st.count_runs() == saved


def test_salvage_keeps_a_finished_run_whose_cell_row_is_lost(tmp_path: Path, capsys, cli) -> None:
    path = _store(tmp_path / "s.db", done=6, total=400)  # enough cell rows for several leaf pages
    with sqlite3.connect(path) as con:
        leaves = [r[0] for r in con.execute("SELECT pageno FROM dbstat WHERE name = 'cells' AND pagetype = 'leaf'")]
        first = con.execute("SELECT cell_key FROM cells ORDER BY rowid LIMIT 1").fetchone()[0]
    assert len(leaves) >= 2
    size = 4096
    with open(path, "r+b") as f:  # the first leaf: it holds the done cells (registered first)
        f.seek((leaves[0] - 1) * size)
        f.write(b"\0" * size)
    rescue = tmp_path / "r.jsonl.xz"
    code, _, err = cli("export", "--store", str(path), "--salvage", "--jsonl", str(rescue), capsys=capsys)
    assert code == 0, err
    line = _one_line(err, "6 done cell(s) saved", "rows that could not be read: cells ")
    assert "of the saved cells from their run alone (their cell row is lost)" in line
    new = tmp_path / "new.db"
    assert cli("import", str(rescue), "--store", str(new), capsys=capsys)[0] == 0
    with Store(new, create=False) as st:
        assert st.count_runs() == 6
        assert st._con.execute("SELECT state FROM cells WHERE cell_key = ?", (first,)).fetchone()[0] == "done"


def test_done_cells_and_their_row_by_row_salvage_agree_on_a_sound_store(tmp_path: Path) -> None:
    path = _store(tmp_path / "s.db", done=4, total=6)
    with Store(path, create=False) as st:
        plain = st.done_cells()
        salvaged, found = st.salvage_done_cells()
    assert salvaged == plain and len(plain) == 4
    assert found.lost == {"experiments": 0, "experiment_cells": 0, "cells": 0, "runs": 0} and not found.without_cell_row


def test_a_store_over_the_bound_checks_its_claim_tables_only(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(store_mod, "CHECK_MAX_BYTES", 0)
    path = _store(tmp_path / "s.db")
    zero_leaf_page(path)
    Store(path, create=False).close()  # the epochs damage waits for a read that reaches it
    cells = _store(tmp_path / "c.db", total=400, done=0)
    zero_leaf_page(cells, "cells")
    with pytest.raises(StoreError, match="damaged"):
        Store(cells, create=False)


def test_the_check_costs_little_on_a_sound_store(tmp_path: Path) -> None:
    path = _store(tmp_path / "s.db")
    t0 = time.perf_counter()
    for _ in range(5):
        Store(path, create=False).close()
    assert (time.perf_counter() - t0) / 5 < 0.5


# -- a done cell whose run is missing --------------------------------------------------------------


def _drop_run(path: Path, key: str) -> None:
    con = sqlite3.connect(path)
    (run_id,) = con.execute("SELECT run_id FROM runs WHERE cell_key = ?", (key,)).fetchone()
    for table in ("epochs", "finals", "runs"):
        con.execute(f"DELETE FROM {table} WHERE run_id = ?", (run_id,))
    con.commit()
    con.close()


def test_a_done_cell_without_its_run_reads_as_not_done(tmp_path: Path, capsys, cli) -> None:
    path = _store(tmp_path / "s.db", done=3, total=3)
    key = cell_key(H, 1)
    _drop_run(path, key)
    code, out, _ = cli("status", "--store", str(path), "--json", capsys=capsys)
    assert json.loads(out)["experiments"][0] == {
        "name": "e",
        "done": 2,
        "running": 0,
        "failed": 0,
        "left": 1,
        "total": 3,
    }
    with Store(path) as st:
        assert st.cell_states([key]) == {key: "pending"}
        assert [c["seed"] for c in st.cells_not_done("e")] == [1]
        assert st.claim("w2", [key]) == [key]
        assert st.commit_result("w2", key, _result(1), PROV)
        assert st.cell_states([key]) == {key: "done"}
        assert st.count_runs(key) == 1


def test_bench_reruns_a_done_cell_whose_run_is_missing(tmp_path: Path, capsys, cli) -> None:
    path = tmp_path / "s.db"
    code, _, err = cli("bench", *TINY, "--seeds", "0,1", "--store", str(path), capsys=capsys)
    assert code == 0, err
    with Store(path, create=False) as st:
        key = st.runs("adhoc")[0]["cell_key"]
    _drop_run(path, key)
    code, _, err = cli("bench", *TINY, "--seeds", "0,1", "--store", str(path), capsys=capsys)
    assert code == 0, err
    assert "2/2 cells done (1 run now, 1 already done)" in err
    with Store(path, create=False) as st:
        assert st.count_runs(key) == 1
        assert st._con.execute("SELECT state FROM cells WHERE cell_key = ?", (key,)).fetchone()[0] == "done"


# -- leases from another host or from the future ---------------------------------------------------


def _grid_key(cli, capsys) -> str:  # noqa: ANN001
    code, out, _ = cli("bench", *TINY, "--seeds", "0", "--dry-run", "--json", capsys=capsys)
    assert code == 0
    return cell_key(json.loads(out)["cells"][0]["config_hash"], 0)


def _held(path: Path, key: str, owner: str, lease_s: float) -> None:
    with Store(path) as st:
        st.register_experiment(
            "adhoc", [CellRecord(key, key[:64], 0, "dqn", "uniform", "map1", {}, "dqn")], source="test"
        )
        assert st.claim(owner, [key], lease_s) == [key]


def test_a_lease_from_the_future_is_reported_and_cleared(tmp_path: Path, capsys, cli) -> None:
    path = tmp_path / "s.db"
    key = _grid_key(cli, capsys)
    _held(path, key, "elsewhere:123:abc", 1e9)
    t0 = time.monotonic()
    code, _, err = cli("bench", *TINY, "--seeds", "0", "--store", str(path), capsys=capsys)
    assert code == 2 and time.monotonic() - t0 < 30
    _one_line(err, "1 cell(s) of adhoc", "lease from the future", "elsewhere:123:abc", "--clear-leases")
    code, _, err = cli("bench", *TINY, "--seeds", "0", "--store", str(path), "--clear-leases", capsys=capsys)
    assert code == 0, err
    assert "--clear-leases: handed back 1 claimed cell(s) of adhoc (elsewhere:123:abc)" in err
    assert "1/1 cells done (1 run now" in err


def test_a_lease_from_another_host_is_reported_then_waited_out(tmp_path: Path, capsys, cli) -> None:
    path = tmp_path / "s.db"
    key = _grid_key(cli, capsys)
    _held(path, key, "elsewhere:123:abc", 2.0)
    code, _, err = cli("bench", *TINY, "--seeds", "0", "--store", str(path), capsys=capsys)
    assert code == 0, err
    lines = err.strip().splitlines()
    assert "claimed by elsewhere:123:abc (lease ends in 2 s" in lines[0] and "--clear-leases" in lines[0]
    assert "1/1 cells done (1 run now" in lines[-1]


def test_foreign_leases_ignore_this_hosts_live_claims(tmp_path: Path) -> None:
    path = _store(tmp_path / "s.db", done=0, total=3)
    keys = [cell_key(H, s) for s in range(3)]
    with Store(path) as st:
        st.claim(store_mod.new_owner(), keys[:1], 30.0)  # this process: alive, in range
        st.claim("far:1:x", keys[1:2], 30.0)
        st.claim("far:1:y", keys[2:], 30.0)
        st._con.execute("UPDATE cells SET lease_expires = 0 WHERE cell_key = ?", (keys[2],))  # expired: free
        assert [(d["cell_key"], d["why"]) for d in st.foreign_leases(keys)] == [(keys[1], "host")]
        assert st.clear_leases(keys) == 1
        assert st.cell_states(keys) == {keys[0]: "running", keys[1]: "pending", keys[2]: "running"}


def test_lease_s_is_bounded(capsys, cli) -> None:
    code, _, err = cli("bench", *TINY, "--lease-s", "1e9", "--dry-run", capsys=capsys)
    assert code == 2
    _one_line(err, "--lease-s", "86400")


# -- Ctrl-C and SIGTERM ----------------------------------------------------------------------------


def test_interrupted_cells_are_left_not_failed(tmp_path: Path) -> None:
    path = _store(tmp_path / "s.db", done=1, total=3)
    with Store(path) as st:
        st.claim("w", [cell_key(H, 1), cell_key(H, 2)])
        st.release("w", [cell_key(H, 1)], error=INTERRUPTED)
        st.release("w", [cell_key(H, 2)], error="Traceback ... ValueError: boom")
        (row,) = st.status()
    assert (row.done, row.running, row.left, row.failed) == (1, 0, 2, 1)


def _running(path: Path) -> int:
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=5)
        n = con.execute("SELECT COUNT(*) FROM cells WHERE state = 'running'").fetchone()[0]
        con.close()
        return int(n)
    except sqlite3.Error:
        return 0


def test_sigterm_prints_one_line_keeps_finished_cells_and_hands_back_the_rest(tmp_path: Path) -> None:
    path = _store(tmp_path / "s.db", done=2, total=2)
    long = [a if a != "train.epochs=1" else "train.epochs=400" for a in TINY]
    proc = subprocess.Popen(
        [sys.executable, "-m", "perdpp.bench", "bench", *long, "--seeds", "0", "--store", str(path)],
        cwd=REPO,
        env=dict(os.environ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    end = time.monotonic() + 120
    while _running(path) < 1:
        assert time.monotonic() < end and proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    _one_line(err, "terminated (SIGTERM)", "finished cells stay", "rerun the same command to resume")
    assert _running(path) == 0
    with Store(path, create=False) as st:
        rows = {r.name: r for r in st.status()}
        assert st.count_runs() == 2
        last = st._con.execute("SELECT last_error FROM cells WHERE state = 'pending'").fetchall()
    assert rows["e"].done == 2
    assert (rows["adhoc"].done, rows["adhoc"].left, rows["adhoc"].failed) == (0, 1, 0)
    assert [r[0] for r in last] == [INTERRUPTED]


def test_a_copy_of_a_damaged_store_keeps_the_original(damaged: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy.db"
    shutil.copy(damaged, copy)
    with pytest.raises(StoreError, match="damaged"):
        Store(copy)
    assert copy.read_bytes() == damaged.read_bytes()


def test_a_sigterm_inside_the_jit_compilers_callbacks_is_delivered_again(monkeypatch: pytest.MonkeyPatch) -> None:
    """An exception raised in llvmlite's ctypes callbacks is dropped, so there the handler re-sends the signal."""
    from types import SimpleNamespace

    from perdpp.bench.commands import bench as bench_cmd

    sent: list[tuple[int, int]] = []
    monkeypatch.setattr(bench_cmd, "REDELIVER_S", 0.0)
    monkeypatch.setattr(bench_cmd.os, "kill", lambda pid, sig: sent.append((pid, sig)))
    in_compiler = SimpleNamespace(f_code=SimpleNamespace(co_filename="/x/site-packages/llvmlite/binding/ee.py"))
    bench_cmd.sigterm_handler(signal.SIGTERM, in_compiler)  # returns: no exception to be swallowed
    deadline = time.monotonic() + 5
    while not sent and time.monotonic() < deadline:
        time.sleep(0.01)
    assert sent == [(os.getpid(), signal.SIGTERM)]
    old = signal.getsignal(signal.SIGTERM)
    try:
        with pytest.raises(bench_cmd.Terminated):
            bench_cmd.sigterm_handler(signal.SIGTERM, SimpleNamespace(f_code=SimpleNamespace(co_filename="loop.py")))
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN  # once: later ones are ignored
    finally:
        signal.signal(signal.SIGTERM, old)
