"""A store's write-ahead log and index files: a log left by a replaced file, commits after a damaged frame,
a store this user cannot write, and sidecars left read-only."""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_bench_store_defence import zero_leaf_page

from perdpp.bench.store import Store, StoreError, open_existing

REPO = Path(__file__).resolve().parents[2]

#: Writes N transactions into the store at ARGV[1] (meta rows, key prefix ARGV[3]) and ends without closing,
#: so the write-ahead log keeps its frames (no checkpoint). ARGV[4] "perdpp": through perdpp's store (as a
#: bench writes), else with plain SQLite (as code from before store ids did).
WRITER = """
import os, sqlite3, sys
if sys.argv[4] == "perdpp":
    from perdpp.bench.store import Store
    st = Store(sys.argv[1], create=False)
    st._con.execute("PRAGMA wal_autocheckpoint = 0")
    for i in range(int(sys.argv[2])):
        with st._write() as con:
            con.execute("INSERT INTO meta VALUES (?, ?)", (f"{sys.argv[3]}{i}", "x" * 3000))
else:
    con = sqlite3.connect(sys.argv[1], isolation_level=None)
    con.execute("PRAGMA wal_autocheckpoint = 0")
    for i in range(int(sys.argv[2])):
        con.execute("BEGIN IMMEDIATE")
        con.execute("INSERT INTO meta VALUES (?, ?)", (f"{sys.argv[3]}{i}", "x" * 3000))
        con.execute("COMMIT")
os._exit(0)
"""


def _store(path: Path, which: str, rows: int = 0) -> Path:
    with Store(path) as st:
        st._con.execute("INSERT INTO meta VALUES ('which', ?)", (which,))
        for i in range(rows):  # pages of its own, so another store's log does not fit it
            st._con.execute("INSERT INTO meta VALUES (?, ?)", (f"fill{i}", "y" * 3000))
    return path


def _log(path: Path, n: int, prefix: str = "w", writer: str = "perdpp") -> None:
    subprocess.run([sys.executable, "-c", WRITER, str(path), str(n), prefix, writer], check=True, cwd=REPO)


def _meta(st: Store, key: str) -> str | None:
    row = st._con.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
    return None if row is None else row[0]


def _drop_id(path: Path) -> None:
    """Make ``path`` a store from before store ids."""
    con = sqlite3.connect(path)
    con.execute("DELETE FROM meta WHERE key = 'store_id'")
    con.commit()
    con.close()


@pytest.mark.parametrize("ids", [True, False], ids=["store-ids", "stores-made-before-ids"])
def test_a_log_left_by_a_replaced_file_is_set_aside_and_the_file_reads_as_it_is(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], ids: bool
) -> None:
    a = _store(tmp_path / "s.db", "A", rows=40)
    b = _store(tmp_path / "b.db", "B")
    if not ids:
        _drop_id(a)
        _drop_id(b)
    _log(a, 20, writer="perdpp" if ids else "sqlite")
    assert (tmp_path / "s.db-wal").stat().st_size > 0
    shutil.copyfile(b, a)  # the user puts another store's file in place; the old log stays beside it
    with open_existing(a) as st:
        assert _meta(st, "which") == "B" and _meta(st, "w0") is None
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "its write-ahead log does not fit the file" in err
    stale = sorted(p.name for p in tmp_path.iterdir() if ".stale-" in p.name)
    assert [n.split(".stale-")[0] for n in stale] == ["s.db-shm", "s.db-wal"]
    assert "left by a file this one replaced" in err  # the log's pages do not fit: read as damaged, file sound
    with Store(a, create=False) as st:  # and it is writable as itself
        st._con.execute("INSERT INTO meta VALUES ('after', '1')")
    assert not capsys.readouterr().err


def test_a_log_of_another_store_is_set_aside_though_the_mix_reads_as_a_sound_store(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Two small stores of one layout: the old log's pages fit the new file, and SQLite would read store A.
    a = _store(tmp_path / "s.db", "A")
    _log(a, 3)
    b = _store(tmp_path / "b.db", "B")
    shutil.copyfile(b, a)
    with open_existing(a) as st:
        assert _meta(st, "which") == "B" and _meta(st, "w0") is None
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the log is store " in err and "set aside as s.db-wal.stale-" in err


def test_a_store_keeps_its_id_and_every_write_logs_it(tmp_path: Path) -> None:
    a = _store(tmp_path / "s.db", "A")
    with Store(a, create=False) as st:
        first = _meta(st, "store_id")
    with Store(a, create=False) as st:
        assert _meta(st, "store_id") == first and len(first or "") == 32
    _log(a, 1, writer="sqlite")
    with Store(a, create=False) as st:
        st.register_experiment("e", [], source="test")
    assert _meta(open_existing(a), "store_id") == first


def test_a_damaged_store_with_a_log_of_its_own_is_still_refused(tmp_path: Path) -> None:
    a = _store(tmp_path / "s.db", "A", rows=40)
    zero_leaf_page(a, "meta")  # damage the file itself, in a page the log does not hold: no set-aside can help
    _log(a, 2, writer="sqlite")  # perdpp would refuse to write into it
    with pytest.raises(StoreError, match="damaged"):
        open_existing(a).close()
    assert not [p for p in tmp_path.iterdir() if ".stale-" in p.name]


def _flip_in_frame(wal: Path, frame: int) -> None:
    data = bytearray(wal.read_bytes())
    page = int.from_bytes(data[8:12], "big")
    data[32 + frame * (24 + page) + 24 + 100] ^= 0xFF
    wal.write_bytes(bytes(data))


def test_commits_after_a_damaged_log_frame_are_reported_and_block_writing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = _store(tmp_path / "s.db", "A")
    _log(a, 6)
    _flip_in_frame(tmp_path / "s.db-wal", 1)
    with open_existing(a) as st:  # reads what SQLite can, and says what it cannot
        assert _meta(st, "which") == "A"
    err = capsys.readouterr().err
    assert "committed transaction(s) lie after a damaged frame" in err and "read as of before the damage" in err
    with pytest.raises(StoreError, match=r"damaged \(s\.db-wal: \d+ committed transaction\(s\) lie after"):
        Store(a, create=False)
    assert (tmp_path / "s.db-wal").stat().st_size > 0  # the log is kept for whoever can recover it
    cli = subprocess.run(
        [sys.executable, "-m", "perdpp.bench", "status", "--store", str(a)], capture_output=True, text=True, cwd=REPO
    )
    assert cli.returncode == 0 and "lie after a damaged frame" in cli.stderr


# -- a store this user cannot write --------------------------------------------------------------------------


def _unprivileged() -> list[str] | None:
    """A command prefix that runs as a user file permissions apply to (None when there is none)."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        return None
    return [setpriv, "--reuid=nobody", "--regid=nogroup", "--clear-groups"]


@pytest.fixture
def shared_dir() -> Iterator[Path]:
    """A folder another user can enter (pytest's own tmp folders are private to this user)."""
    d = Path(tempfile.mkdtemp(prefix="perdpp-sidecars-"))
    d.chmod(0o755)
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


def _as_user(prefix: list[str], code: str, *args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    return subprocess.run([*prefix, sys.executable, "-c", code, *args], capture_output=True, text=True, env=env)


OPEN_READ = """
import sys
from perdpp.bench.store import open_existing, StoreError
try:
    with open_existing(sys.argv[1]) as st:
        print(st._con.execute("SELECT value FROM meta WHERE key = 'which'").fetchone()[0])
except StoreError as exc:
    print("ERR", exc)
"""
OPEN_WRITE = """
import sys
from perdpp.bench.store import Store, StoreError
try:
    with Store(sys.argv[1], create=False) as st:
        st._con.execute("INSERT INTO meta VALUES ('by-user', '1')")
        print("wrote")
except StoreError as exc:
    print("ERR", exc)
"""


def _can_run(prefix: list[str]) -> bool:
    return _as_user(prefix, "import perdpp.bench.store").returncode == 0


def test_a_store_in_a_folder_this_user_cannot_write_is_read(shared_dir: Path) -> None:
    prefix = _unprivileged()
    if prefix is None or not _can_run(prefix):
        pytest.skip("no unprivileged user that can run the suite here")
    a = _store(shared_dir / "s.db", "A")
    if not prefix:
        shared_dir.chmod(0o555)
    try:
        out = _as_user(prefix, OPEN_READ, str(a)).stdout.strip()
        assert out == "A"
        assert sorted(p.name for p in shared_dir.iterdir()) == ["s.db"]  # nothing left beside it
        if prefix:
            _log(a, 3)  # the owner's log, with commits, and no index file this user could open
            (shared_dir / "s.db-shm").unlink()
            out = _as_user(prefix, OPEN_READ, str(a)).stdout.strip()
            assert out.startswith("ERR ") and "its write-ahead log s.db-wal holds commits" in out
    finally:
        shared_dir.chmod(0o755)


def test_sidecars_left_read_only_follow_the_store_when_it_is_writable_again(shared_dir: Path) -> None:
    prefix = _unprivileged()
    if prefix is None or not _can_run(prefix):
        pytest.skip("no unprivileged user that can run the suite here")
    a = _store(shared_dir / "s.db", "A")
    if prefix:  # the unprivileged user owns the folder and the store, as a user owns theirs
        for p in (shared_dir, a):
            os.chown(p, 65534, 65534)
    a.chmod(0o444)
    assert _as_user(prefix, OPEN_READ, str(a)).stdout.strip() == "A"
    a.chmod(0o644)
    assert _as_user(prefix, OPEN_WRITE, str(a)).stdout.strip() == "wrote"
    for side in shared_dir.iterdir():
        assert side.stat().st_mode & 0o200, side.name


def test_a_foreign_users_sidecar_is_one_line(shared_dir: Path) -> None:
    prefix = _unprivileged()
    if not prefix or not _can_run(prefix):
        pytest.skip("needs root to make another user's file")
    a = _store(shared_dir / "s.db", "A")
    for p in (shared_dir, a):
        os.chown(p, 65534, 65534)
    shm = shared_dir / "s.db-shm"
    shm.write_bytes(b"")
    shm.chmod(0o444)  # root's, not the user's
    out = _as_user(prefix, OPEN_WRITE, str(a)).stdout.strip()
    assert out.startswith("ERR ") and "s.db-shm beside it is not writable by this user (another user's" in out
    assert sqlite3.connect(a).execute("SELECT value FROM meta WHERE key = 'which'").fetchone()[0] == "A"
