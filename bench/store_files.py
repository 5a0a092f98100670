"""A store's files on disk beside the SQLite file itself: its write-ahead log (``-wal``) and shared-memory
index (``-shm``).

- Reading a store this user cannot write (``perdpp status``, ``export``, ``leaderboard`` on a read-only file
  or in a read-only folder): SQLite's read-only mode still needs a ``-shm`` it can open or create. Without a
  ``-wal`` the file alone is the whole store, and it is read as an immutable file; with one that cannot be
  opened, the store is refused in one line (reading the file alone would silently miss the log's commits).
- Sidecars SQLite made while the store was read-only keep the file's mode of then (0444): when the store is
  writable again and this user owns them, they are given the file's mode, so the store is not still
  reported read-only; sidecars of another user are reported in one line.
- A log that is not the file's own (the file was replaced, by a copy or a move, and the old ``-wal`` stayed
  beside it): SQLite would apply the old log's pages to the new file, which then reads as the old store, or
  as damaged. Every store holds a random id (``meta.store_id``) and every write transaction rewrites its row,
  so a log always holds the page with its own store's id: when that id is not the one the file alone holds,
  or when the file alone is sound and the file with the log is not (a store made before ids), the log and
  its index are set aside under a new name (never deleted) and the store reads as what its file holds. A
  log of the same store beside an older copy of its file (a backup put back) is not told apart.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import stat
import tempfile
import time
from pathlib import Path

SIDECARS = ("-wal", "-shm")
#: A read-only open that fails in a folder this user can write is tried this many times, this far apart.
_RETRIES = 40
_RETRY_S = 0.05


class SidecarProblem(Exception):
    """A store's sidecar files stop it being used as asked; the message says which file and what to do."""


def sidecar(path: Path, suffix: str) -> Path:
    """The sidecar ``suffix`` (``-wal`` or ``-shm``) of the store at ``path``."""
    return path.with_name(path.name + suffix)


def uri(path: Path, *, read_only: bool = False, immutable: bool = False) -> str:
    """The SQLite URI of the file ``path``, every character of its name percent-encoded where a URI would read
    it (``#``, ``?``, ``%``, a ``file:`` prefix are then just characters of the name)."""
    query = [q for q, on in (("mode=ro", read_only or immutable), ("immutable=1", immutable)) if on]
    return path.resolve().as_uri() + ("?" + "&".join(query) if query else "")


def _cannot_write(exc: sqlite3.Error) -> bool:
    low = str(exc).lower()
    return "readonly" in low or "read-only" in low or "unable to open" in low


def connect_read_only(path: Path, timeout: float) -> sqlite3.Connection:
    """A read-only connection to the store at ``path`` that can read it (see the module docstring).

    ``SidecarProblem`` when a ``-wal`` exists that this user cannot open; other SQLite errors propagate.
    """
    # Where this user can write the folder, a read-only open that fails is another process setting up the log
    # (a store being created, its log index being rebuilt): it is tried again, and never read as immutable,
    # which would miss what that process has committed to its log.
    writable = os.access(path.parent, os.W_OK) and os.access(path, os.W_OK)
    tries = _RETRIES if writable else 1
    for attempt in range(tries):
        con = sqlite3.connect(uri(path, read_only=True), uri=True, timeout=timeout, check_same_thread=False)
        try:
            con.execute("SELECT count(*) FROM sqlite_master").fetchone()
            return con
        except sqlite3.OperationalError as exc:
            con.close()
            if not _cannot_write(exc) or attempt == tries - 1 and writable:
                raise
        time.sleep(_RETRY_S)
    wal = sidecar(path, "-wal")
    if wal.exists() and wal.stat().st_size > 0:
        raise SidecarProblem(
            f"cannot be read by this user: its write-ahead log {wal.name} holds commits, and SQLite cannot open "
            f"{sidecar(path, '-shm').name} beside it (the folder or that file is not writable); open the store "
            "once as its owner (perdpp status) to fold the log into the file, or copy the store with its -wal "
            "and -shm files into a folder of yours"
        )
    con = sqlite3.connect(uri(path, immutable=True), uri=True, timeout=timeout, check_same_thread=False)
    con.execute("SELECT count(*) FROM sqlite_master").fetchone()
    return con


def fix_modes(path: Path) -> list[Path]:
    """Give this user's non-writable sidecars of a writable store the store file's mode; returns those fixed.

    ``SidecarProblem`` for a non-writable sidecar of another user (nothing is changed then).
    """
    if not os.access(path, os.W_OK):
        return []
    fixed = []
    mode = stat.S_IMODE(path.stat().st_mode)
    for suffix in SIDECARS:
        side = sidecar(path, suffix)
        try:
            st = side.stat()
        except FileNotFoundError:
            continue
        if os.access(side, os.W_OK):
            continue
        if st.st_uid != os.geteuid():
            raise SidecarProblem(
                f"{side.name} beside it is not writable by this user (another user's, uid {st.st_uid}), though "
                f"the store file is; have its owner remove {side.name} while no process uses the store"
            )
        os.chmod(side, mode | stat.S_IRUSR | stat.S_IWUSR)
        fixed.append(side)
    return fixed


def sound_alone(path: Path) -> bool:
    """Whether the store file without its sidecars reads as a sound SQLite database (checked on a private
    copy, so the real files are not touched)."""
    with tempfile.TemporaryDirectory(prefix="perdpp-store-check-") as tmp:
        copy = Path(tmp) / "alone.db"
        shutil.copyfile(path, copy)
        try:
            con = sqlite3.connect(uri(copy), uri=True)
            try:
                con.execute("PRAGMA journal_mode = DELETE")
                return [str(r[0]) for r in con.execute("PRAGMA quick_check(1)")] == ["ok"]
            finally:
                con.close()
        except sqlite3.DatabaseError:
            return False


def file_store_id(path: Path) -> str | None:
    """The store id (``meta.store_id``) the file itself holds, its write-ahead log left out (SQLite reads an
    immutable file without the log); None when the file holds none or cannot be read so."""
    try:
        con = sqlite3.connect(uri(path, immutable=True), uri=True)
        try:
            row = con.execute("SELECT value FROM meta WHERE key = 'store_id'").fetchone()
        finally:
            con.close()
    except sqlite3.Error:
        return None
    return None if row is None else str(row[0])


def has_log(path: Path) -> bool:
    """Whether the store has a non-empty ``-wal`` beside it."""
    wal = sidecar(path, "-wal")
    return wal.exists() and wal.stat().st_size > 0


def set_aside(path: Path) -> list[Path]:
    """Rename the store's sidecars to ``<name>-wal.stale-<UTC time>`` (and ``-shm``); returns the new paths."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    moved = []
    for suffix in SIDECARS:
        side = sidecar(path, suffix)
        if side.exists():
            target = side.with_name(f"{side.name}.stale-{stamp}")
            side.rename(target)
            moved.append(target)
    return moved
