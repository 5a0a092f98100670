"""perdpp.bench.wal_scan against real SQLite WAL files, and SQLite's own recovery of the same files.

Each log comes from the stdlib ``sqlite3``: a table made in one transaction (pages 1 and 2,
two frames, the second a commit) and then one single-row insert per transaction (one
commit frame each). The log and the database file are copied while the writer is still
open, before any checkpoint, so the copied database holds only what the log adds to it.
"""

from __future__ import annotations

import os
import random
import sqlite3
import struct
from pathlib import Path

import pytest

from perdpp.bench import wal_scan
from perdpp.bench.wal_scan import WalReport, scan, wal_checksum

INSERTS = 6
FRAMES = 2 + INSERTS  # the CREATE TABLE transaction writes two frames


def _reference_checksum(data: bytes, big_endian: bool, seed: tuple[int, int] = (0, 0)) -> tuple[int, int]:
    """The WAL checksum word by word, as the format document states it."""
    s0, s1 = seed
    words = struct.unpack(f"{'>' if big_endian else '<'}{len(data) // 4}I", data)
    for x0, x1 in zip(words[0::2], words[1::2]):
        s0 = (s0 + x0 + s1) & 0xFFFFFFFF
        s1 = (s1 + x1 + s0) & 0xFFFFFFFF
    return s0, s1


def _page_size(wal: bytes) -> int:
    return struct.unpack(">I", wal[8:12])[0]


def _frame_offset(wal: bytes, index: int) -> int:
    return wal_scan.HEADER_SIZE + index * (wal_scan.FRAME_HEADER_SIZE + _page_size(wal))


def _make_log(tmp_path: Path, inserts: int = INSERTS) -> tuple[bytes, bytes]:
    """``(database bytes, log bytes)`` copied while the writer is open: rows 0..inserts-1, one per transaction."""
    src = tmp_path / "src"
    src.mkdir()
    conn = sqlite3.connect(src / "a.db", isolation_level=None)
    try:
        assert conn.execute("PRAGMA journal_mode=WAL").fetchone()[0] == "wal"
        conn.execute("PRAGMA wal_autocheckpoint=0")
        conn.execute("CREATE TABLE t(x INTEGER)")
        for i in range(inserts):
            conn.execute("INSERT INTO t VALUES (?)", (i,))
        return (src / "a.db").read_bytes(), (src / "a.db-wal").read_bytes()
    finally:
        conn.close()


def _sqlite_view(tmp_path: Path, db: bytes, wal: bytes, name: str) -> tuple[list[int] | None, int]:
    """What SQLite recovers from ``db`` with ``wal`` beside it: ``(rows of t or None without t, frames in use)``."""
    where = tmp_path / name
    where.mkdir()
    (where / "c.db").write_bytes(db)
    (where / "c.db-wal").write_bytes(wal)
    conn = sqlite3.connect(where / "c.db", isolation_level=None)
    try:
        tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")]
        rows = [r[0] for r in conn.execute("SELECT x FROM t ORDER BY x")] if "t" in tables else None
        # PRAGMA wal_checkpoint answers (busy, frames in the log as recovered, frames checkpointed).
        in_use = conn.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchone()[1]
        return rows, in_use
    finally:
        conn.close()


def _write(tmp_path: Path, wal: bytes, name: str = "x.db-wal") -> Path:
    path = tmp_path / name
    path.write_bytes(wal)
    return path


def _flip(wal: bytes, offset: int) -> bytes:
    out = bytearray(wal)
    out[offset] ^= 0x40
    return bytes(out)


def _rechecksum(wal: bytes, big_endian: bool) -> bytes:
    """``wal`` with the magic for ``big_endian`` and every checksum recomputed by the reference, frame after frame."""
    out = bytearray(wal)
    struct.pack_into(">I", out, 0, wal_scan.MAGIC_BE if big_endian else wal_scan.MAGIC_LE)
    sums = _reference_checksum(bytes(out[:24]), big_endian)
    struct.pack_into(">2I", out, 24, *sums)
    frame = wal_scan.FRAME_HEADER_SIZE + _page_size(wal)
    for start in range(wal_scan.HEADER_SIZE, len(out) - frame + 1, frame):
        sums = _reference_checksum(bytes(out[start : start + 8]), big_endian, sums)
        sums = _reference_checksum(bytes(out[start + 24 : start + frame]), big_endian, sums)
        struct.pack_into(">2I", out, start + 16, *sums)
    return bytes(out)


@pytest.fixture(params=[None, 1, 3], ids=["block=4MiB", "block=1frame", "block=3frames"])
def block_frames(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """Read the log in blocks of one and of three frames too, so that the state across blocks is exercised."""
    if request.param is not None:
        monkeypatch.setattr(wal_scan, "_BLOCK_BYTES", request.param * (wal_scan.FRAME_HEADER_SIZE + 4096))


@pytest.mark.parametrize("big_endian", [False, True])
@pytest.mark.parametrize("pairs", [0, 1, 3, 513])
def test_checksum_matches_the_reference(big_endian: bool, pairs: int) -> None:
    rng = random.Random(pairs * 2 + big_endian)
    data = rng.randbytes(8 * pairs)
    for seed in [(0, 0), (rng.getrandbits(32), rng.getrandbits(32)), (0xFFFFFFFF, 0xFFFFFFFF)]:
        assert wal_checksum(data, big_endian=big_endian, seed=seed) == _reference_checksum(data, big_endian, seed)


def test_checksum_needs_whole_word_pairs() -> None:
    with pytest.raises(ValueError, match="multiple of 8"):
        wal_checksum(b"\0" * 12, big_endian=False)


def test_reference_reproduces_sqlites_checksums(tmp_path: Path) -> None:
    _, wal = _make_log(tmp_path)
    assert struct.unpack(">I", wal[:4])[0] in (wal_scan.MAGIC_LE, wal_scan.MAGIC_BE)
    big = struct.unpack(">I", wal[:4])[0] == wal_scan.MAGIC_BE
    assert _rechecksum(wal, big) == wal


def test_intact_log(tmp_path: Path, block_frames: None) -> None:
    db, wal = _make_log(tmp_path)
    assert scan(_write(tmp_path, wal)) == WalReport(frames=FRAMES, valid=FRAMES, lost_commits=0, header_ok=True)
    assert _sqlite_view(tmp_path, db, wal, "sqlite") == (list(range(INSERTS)), FRAMES)


@pytest.mark.parametrize("big_endian", [False, True])
def test_both_checksum_byte_orders(tmp_path: Path, big_endian: bool) -> None:
    db, wal = _make_log(tmp_path)
    other = _rechecksum(wal, big_endian)
    assert struct.unpack(">I", other[:4])[0] == (wal_scan.MAGIC_BE if big_endian else wal_scan.MAGIC_LE)
    assert scan(_write(tmp_path, other)) == WalReport(frames=FRAMES, valid=FRAMES, lost_commits=0, header_ok=True)
    # SQLite reads either order on any machine: it accepts the rewritten log whole.
    assert _sqlite_view(tmp_path, db, other, "sqlite") == (list(range(INSERTS)), FRAMES)
    damaged = _flip(other, _frame_offset(other, 3) + wal_scan.FRAME_HEADER_SIZE + 1000)
    assert scan(_write(tmp_path, damaged, "d.db-wal")) == WalReport(
        frames=FRAMES, valid=3, lost_commits=FRAMES - 4, header_ok=True
    )


def test_torn_tail_loses_nothing_committed(tmp_path: Path, block_frames: None) -> None:
    db, wal = _make_log(tmp_path)
    page = _page_size(wal)
    torn = wal[: _frame_offset(wal, FRAMES - 1) + (wal_scan.FRAME_HEADER_SIZE + page) // 2]
    report = scan(_write(tmp_path, torn))
    assert report == WalReport(frames=FRAMES - 1, valid=FRAMES - 1, lost_commits=0, header_ok=True)
    assert _sqlite_view(tmp_path, db, torn, "sqlite") == (list(range(INSERTS - 1)), FRAMES - 1)


def test_half_written_last_frame_loses_nothing_committed(tmp_path: Path, block_frames: None) -> None:
    db, wal = _make_log(tmp_path)
    page = _page_size(wal)
    out = bytearray(wal)
    start = _frame_offset(wal, FRAMES - 1) + wal_scan.FRAME_HEADER_SIZE + page // 2
    out[start : start + page // 2] = bytes(page // 2)
    report = scan(_write(tmp_path, bytes(out)))
    assert report == WalReport(frames=FRAMES, valid=FRAMES - 1, lost_commits=0, header_ok=True)
    assert _sqlite_view(tmp_path, db, bytes(out), "sqlite") == (list(range(INSERTS - 1)), FRAMES - 1)


def test_flipped_byte_mid_log_drops_later_commits(tmp_path: Path, block_frames: None) -> None:
    db, wal = _make_log(tmp_path)
    # Frame 3 is the second insert (row 1); frames 4..7 are the commits of rows 2..5.
    damaged = _flip(wal, _frame_offset(wal, 3) + wal_scan.FRAME_HEADER_SIZE + 2000)
    report = scan(_write(tmp_path, damaged))
    assert report == WalReport(frames=FRAMES, valid=3, lost_commits=FRAMES - 4, header_ok=True)
    assert report.lost_commits >= 1 and report.valid < report.frames
    # SQLite opens the damaged log without an error and silently drops rows 1..5.
    assert _sqlite_view(tmp_path, db, damaged, "damaged") == ([0], 3)
    assert _sqlite_view(tmp_path, db, wal, "intact") == (list(range(INSERTS)), FRAMES)


def test_damaged_stored_checksum_costs_the_next_frame_too(tmp_path: Path, block_frames: None) -> None:
    db, wal = _make_log(tmp_path)
    # Frame 3's stored checksum is the seed of frame 4's: both fail, frames 5..7 are intact.
    damaged = _flip(wal, _frame_offset(wal, 3) + 18)
    assert scan(_write(tmp_path, damaged)) == WalReport(frames=FRAMES, valid=3, lost_commits=FRAMES - 5, header_ok=True)
    assert _sqlite_view(tmp_path, db, damaged, "sqlite") == ([0], 3)


def test_frames_with_other_salts_are_not_lost_commits(tmp_path: Path) -> None:
    _, wal = _make_log(tmp_path)
    damaged = bytearray(_flip(wal, _frame_offset(wal, 3) + wal_scan.FRAME_HEADER_SIZE + 2000))
    salt_at = _frame_offset(wal, 5) + 8
    damaged[salt_at] ^= 1  # salts are outside the checksum: frame 6 still chains from frame 5
    assert scan(_write(tmp_path, bytes(damaged))) == WalReport(
        frames=FRAMES, valid=3, lost_commits=FRAMES - 5, header_ok=True
    )


def test_frames_left_from_before_a_log_restart_are_not_lost_commits(tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir()
    conn = sqlite3.connect(src / "a.db", isolation_level=None)
    try:
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA wal_autocheckpoint=0")
        conn.execute("CREATE TABLE t(x INTEGER)")
        for i in range(INSERTS):
            conn.execute("INSERT INTO t VALUES (?)", (i,))
        assert conn.execute("PRAGMA wal_checkpoint(RESTART)").fetchone() == (0, FRAMES, FRAMES)
        # The next writer starts the log again from its first frame, with new salts.
        conn.execute("INSERT INTO t VALUES (?)", (INSERTS,))
        db, wal = (src / "a.db").read_bytes(), (src / "a.db-wal").read_bytes()
    finally:
        conn.close()
    assert scan(_write(tmp_path, wal)) == WalReport(frames=FRAMES, valid=1, lost_commits=0, header_ok=True)
    assert _sqlite_view(tmp_path, db, wal, "sqlite") == (list(range(INSERTS + 1)), 1)


@pytest.mark.parametrize("offset", [0, 3, 26, 31], ids=["magic", "magic-low-byte", "checksum-1", "checksum-2"])
def test_bad_header(tmp_path: Path, offset: int) -> None:
    db, wal = _make_log(tmp_path)
    damaged = _flip(wal, offset)
    assert scan(_write(tmp_path, damaged)) == WalReport(frames=FRAMES, valid=0, lost_commits=0, header_ok=False)
    # SQLite ignores the log: the table made in it is not there.
    assert _sqlite_view(tmp_path, db, damaged, "sqlite") == (None, 0)


def _with_header_field(wal: bytes, offset: int, value: int) -> bytes:
    """``wal`` with the header integer at ``offset`` set to ``value`` and the header checksum recomputed."""
    out = bytearray(wal)
    struct.pack_into(">I", out, offset, value)
    struct.pack_into(">2I", out, 24, *_reference_checksum(bytes(out[:24]), big_endian=False))
    return bytes(out)


def test_other_version(tmp_path: Path) -> None:
    db, wal = _make_log(tmp_path)
    other = _with_header_field(wal, 4, wal_scan.VERSION + 1)
    assert scan(_write(tmp_path, other)) == WalReport(frames=FRAMES, valid=0, lost_commits=0, header_ok=False)
    # Unlike a damaged header, a log of another version is an error to SQLite, not ignored.
    with pytest.raises(sqlite3.OperationalError, match="unable to open"):
        _sqlite_view(tmp_path, db, other, "sqlite")


@pytest.mark.parametrize("page_size", [0, 256, 1000, 131072])
def test_illegal_page_size(tmp_path: Path, page_size: int) -> None:
    db, wal = _make_log(tmp_path)
    odd = _with_header_field(wal, 8, page_size)
    assert scan(_write(tmp_path, odd)) == WalReport(frames=0, valid=0, lost_commits=0, header_ok=False)
    assert _sqlite_view(tmp_path, db, odd, "sqlite") == (None, 0)


def test_missing_short_and_empty_logs(tmp_path: Path) -> None:
    assert scan(tmp_path / "absent.db-wal") is None
    assert scan(os.fspath(tmp_path / "absent.db-wal")) is None
    assert scan(_write(tmp_path, b"", "empty")) is None
    _, wal = _make_log(tmp_path)
    assert scan(_write(tmp_path, wal[:31], "short")) is None
    assert scan(_write(tmp_path, wal[:32], "header")) == WalReport(frames=0, valid=0, lost_commits=0, header_ok=True)
    part = wal[: _frame_offset(wal, 0) + 100]
    assert scan(_write(tmp_path, part, "part")) == WalReport(frames=0, valid=0, lost_commits=0, header_ok=True)


def test_directory_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(OSError):
        scan(tmp_path)
