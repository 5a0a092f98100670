"""Store faults: each is one line naming the file and what is wrong, exit 2, nothing half-written."""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

import pytest

from perdpp.bench.store import CellRecord, Provenance, Store, StoreError

PROV = Provenance("0.1.0", "abc123", False, {"numpy": "2"}, {"host": "test"})
H = "h" * 64


def _result(seed: int) -> dict:
    return {
        "seed": seed,
        "map_digest": "d" * 8,
        "final_success": 0.5,
        "convergence_epoch": 1,
        "curve": [{"epoch": e, "success_rate": e / 2, "mean_return": 1.0, "episodes": 5} for e in range(2)],
    }


def _store(path: Path, done: int = 2, total: int = 2) -> Path:
    """A store with one experiment of ``total`` cells, ``done`` of them finished."""
    with Store(path) as st:
        cells = [
            CellRecord(f"{H}:{s}", H, s, "dqn", "uniform", "map1", {"env.map": "map1"}, "dqn+uniform")
            for s in range(total)
        ]
        st.register_experiment("e", cells, source="test")
        for c in cells[:done]:
            st.claim("w", [c.cell_key])
            st.commit_result("w", c.cell_key, _result(c.seed), PROV, group_seeds=[c.seed])
        st._con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    return path


def _one_line(err: str, *needles: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], (n, err)


COMMANDS = {
    "status": lambda tmp: ["status"],
    "export": lambda tmp: ["export", "--csv", str(tmp / "csv")],
    "leaderboard": lambda tmp: ["leaderboard", "--out", str(tmp / "lb")],
    "bench": lambda tmp: [
        "bench",
        "--runs",
        "dqn",
        "--maps",
        "map1",
        "--seeds",
        "0",
        "--quiet",
        "--experiment",
        "e2",
        "--set",
        "train.epochs=1",
        "--set",
        "train.epoch_steps=20",
        "--set",
        "agent.learning_starts=10",
        "--set",
        "train.final_window=1",
        "--set",
        "env.max_episode_steps=20",
    ],
}


def _damage(path: Path) -> None:
    data = bytearray(path.read_bytes())
    page = 4096
    assert len(data) > 3 * page
    data[2 * page :] = b"\xff" * (len(data) - 2 * page)  # every page past meta's: not a b-tree page
    path.write_bytes(bytes(data))


def _text_version(path: Path) -> None:
    con = sqlite3.connect(path)
    con.execute("UPDATE meta SET value = 'one' WHERE key = 'schema_version'")
    con.commit()
    con.close()


def _meta_only(path: Path) -> None:
    path.unlink()
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
    con.execute("INSERT INTO meta VALUES ('schema_version', '1')")
    con.commit()
    con.close()


FAULTS = {
    "damaged page": (_damage, "damaged"),
    "text schema_version": (_text_version, "schema_version 'one' is not a number"),
    "meta only": (_meta_only, "missing tables"),
}


@pytest.mark.parametrize("fault", sorted(FAULTS))
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_store_fault_is_one_line_exit_2(fault: str, command: str, tmp_path: Path, capsys, cli) -> None:
    path = _store(tmp_path / "s.db")
    make, phrase = FAULTS[fault]
    make(path)
    code, _, err = cli(*COMMANDS[command](tmp_path), "--store", str(path), capsys=capsys)
    assert code == 2, err
    _one_line(err, str(path), phrase)
    assert not (tmp_path / "csv").exists() and not (tmp_path / "lb").exists()


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_store_path_that_cannot_be_a_file(command: str, tmp_path: Path, capsys, cli) -> None:
    folder = tmp_path / "dir"
    folder.mkdir()
    code, _, err = cli(*COMMANDS[command](tmp_path), "--store", str(folder), capsys=capsys)
    assert code == 2
    _one_line(err, str(folder), "is a folder")
    afile = tmp_path / "plain"
    afile.write_text("x")
    code, _, err = cli(*COMMANDS[command](tmp_path), "--store", str(afile / "s.db"), capsys=capsys)
    assert code == 2
    _one_line(err, str(afile / "s.db"), "not a folder")
    assert afile.read_text() == "x"


def test_full_disk_and_read_only_are_store_errors(tmp_path: Path) -> None:
    path = _store(tmp_path / "s.db", done=0, total=40)
    with Store(path) as st:
        pages = st._con.execute("PRAGMA page_count").fetchone()[0]
        st._con.execute(f"PRAGMA max_page_count = {pages}")  # SQLite's own "database or disk is full"
        big = {**_result(0), "blob": "x" * 200_000}
        st.claim("w", [f"{H}:0"])
        with pytest.raises(StoreError, match=r"s\.db: disk full"):
            st.commit_result("w", f"{H}:0", big, PROV, group_seeds=[0])
    with Store(path) as st:
        st._con.execute("PRAGMA query_only = 1")  # as a read-only file or mount
        with pytest.raises(StoreError, match=r"s\.db: read-only"):
            st.claim("w", [f"{H}:1"])


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes through file permissions")
def test_read_only_store_in_bench_is_one_line(tmp_path: Path, capsys, cli) -> None:
    path = _store(tmp_path / "s.db")
    path.chmod(0o444)
    tmp_path.chmod(0o555)
    try:
        code, _, err = cli(*COMMANDS["bench"](tmp_path), "--store", str(path), capsys=capsys)
    finally:
        tmp_path.chmod(0o755)
    assert code == 2
    _one_line(err, str(path), "read-only")


def test_export_writes_nothing_half(tmp_path: Path, capsys, cli, monkeypatch) -> None:
    path = _store(tmp_path / "s.db")
    out = tmp_path / "csv"
    assert cli("export", "--store", str(path), "--csv", str(out), capsys=capsys)[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # A fault half-way (the runs table cannot be read): the earlier export stays as it was.
    real = Store.iter_table

    def failing(self, name):  # noqa: ANN001, ANN202
        if name == "runs":
            raise StoreError(f"{self.path}: damaged (database disk image is malformed)")
        return real(self, name)

    monkeypatch.setattr(Store, "iter_table", failing)
    code, _, err = cli("export", "--store", str(path), "--csv", str(out), capsys=capsys)
    assert code == 2
    _one_line(err, "damaged")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    fresh = tmp_path / "new"
    assert cli("export", "--store", str(path), "--csv", str(fresh), capsys=capsys)[0] == 2
    assert not fresh.exists()


def test_leaderboard_of_an_empty_store_or_unknown_experiment(tmp_path: Path, capsys, cli) -> None:
    Store(tmp_path / "empty.db").close()
    out = tmp_path / "lb"
    code, _, err = cli("leaderboard", "--store", str(tmp_path / "empty.db"), "--out", str(out), capsys=capsys)
    assert code == 2
    _one_line(err, "empty.db", "no experiments")
    assert not out.exists()
    path = _store(tmp_path / "s.db")
    code, _, err = cli("leaderboard", "--store", str(path), "--out", str(out), "--experiment", "nope", capsys=capsys)
    assert code == 2
    _one_line(err, "'nope'")
    assert not out.exists()


def test_leaderboard_of_an_unfinished_experiment_names_the_missing_cells(tmp_path: Path, capsys, cli) -> None:
    path = _store(tmp_path / "s.db", done=2, total=4)
    code, _, err = cli(
        "leaderboard", "--store", str(path), "--out", str(tmp_path / "lb"), "--reps", "100", capsys=capsys
    )
    assert code == 0, err
    missing = [ln for ln in err.splitlines() if "not done" in ln]
    assert len(missing) == 1, err
    assert "e: 2 of 4 cells not done" in missing[0] and "dqn+uniform map1 seeds 2,3" in missing[0]


def test_the_missing_cells_line_of_a_large_grid_names_a_few_and_counts_the_rest(capsys) -> None:
    from types import SimpleNamespace

    from perdpp.bench.commands.leaderboard import MISSING_NAMED, _report_missing

    cells = [
        {"label": label, "variant": "", "map": f"sparse16@{m}", "seed": seed}
        for label in ("dqn+uniform", "nstep+per")
        for m in range(10)
        for seed in range(3)
    ]
    store = SimpleNamespace(cells_not_done=lambda name: cells, status=lambda: [SimpleNamespace(name="g", total=90)])
    _report_missing(store, "g")
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1
    assert "g: 60 of 90 cells not done" in err
    assert "dqn+uniform sparse16@0 seeds 0,1,2" in err
    assert f"dqn+uniform sparse16@{MISSING_NAMED - 1} seeds" in err
    assert f"dqn+uniform sparse16@{MISSING_NAMED} seeds" not in err
    assert f"and {30 - 3 * MISSING_NAMED} more of dqn+uniform, 30 more of nstep+per" in err
