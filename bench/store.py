"""The results store: one SQLite file holding cells, claims, runs and metrics.

Tables (schema version :data:`SCHEMA_VERSION`, kept in ``meta``):

- ``experiments``: a named grid (a preset, a TOML file or command-line flags)
  with its description, protocol text and spec.
- ``cells``: one row per cell (config hash, seed and results revision: the
  key :func:`cell_key` spells), its claim state (``pending``/``running``/``done``),
  the claim's owner and lease expiry.
- ``experiment_cells``: which cells make up which experiment (a cell can serve
  several experiments; it is run once).
- ``runs``: one row per finished run of a cell: the full config with its hash,
  agent, sampler, map and map digest, seed, code version, commit and dirty
  flag, results revision, package versions, machine, the whole result JSON.
  ``--fresh`` marks earlier runs ``superseded`` instead of deleting them.
- ``epochs``: the per-epoch curve of each run; ``finals``: its final metrics.

Concurrency: several processes may share a store. Every write is a short
``BEGIN IMMEDIATE`` transaction (one writer at a time, readers unblocked in WAL
mode), so a claim is atomic. A claim carries a lease its worker renews; a claim
whose lease expired, or whose owner is a dead process on this host, may be
taken over. A partial unique index allows one live run per cell, so a cell is
never stored twice even if two workers finish it.

Faults: every SQLite or file-system error (a damaged page, a read-only file, a full
disk, a path that cannot be a file, an incomplete schema) becomes a
:class:`StoreError` with one line naming the file and what is wrong, which the CLI
prints with exit code 2. Opening an existing store checks it first
(:func:`integrity_problem`: SQLite's ``PRAGMA quick_check``, bounded by
:data:`CHECK_MAX_BYTES`), so a damaged store is refused before anything reads or writes
it, with the way to recover (:data:`RECOVER`). Only ``perdpp bench``, before its workers start, and
``perdpp import`` create a store; every other opening (workers, heartbeats, progress) needs the file to exist,
and each write checks the file is still the one opened, so a store deleted or replaced
during a run stops it instead of being recreated empty under the old write-ahead log.

A cell is done when its row says ``done`` and it has a live run: a done row whose run is
missing reads as pending everywhere (status, the cells a bench runs, claims), and
registering an experiment writes it back as pending.

Leases: a claim held by an owner on another host, or whose lease ends further ahead than
any bench sets one (:data:`MAX_LEASE_S`) or whose claim time lies ahead of this clock, is
a *foreign* lease (:meth:`Store.foreign_leases`); :meth:`Store.clear_leases` hands such
claims back (``perdpp bench --clear-leases``).

Results revisions (:mod:`perdpp.bench.revision`): a cell of another revision is
another cell, so code at a newer revision finds its cells pending and runs them,
while the older revision's cells and runs stay as they were. Reading an
experiment, a cell with no run of its own shows the run of the newest older
revision of the same config hash and seed, marked with that revision. The
``revision`` columns are added to a store that lacks them when it is opened for
writing (its cells and runs are revision 1); a store opened only for reading is
left as it is and reads as revision 1. The columns keep :data:`SCHEMA_VERSION`:
code that does not know them reads such a store and writes revision-1 rows.

Copies: :meth:`Store.done_cells` gives each done cell with its live run as plain
JSON data (what ``perdpp export --jsonl`` writes) and :meth:`Store.import_cells`
puts such copies into a store in one transaction, deriving the epochs and finals
rows exactly as a worker's commit does, so a store rebuilt from a copy reads the
same as the store copied.
"""

from __future__ import annotations

import functools
import json
import os
import re
import socket
import sqlite3
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from perdpp.bench import revision as _revision
from perdpp.bench import store_files, wal_scan
from perdpp.bench.archive import CONTENT_FIELDS, comparable
from perdpp.bench.errors import UserError
from perdpp.bench.liveness import process_gone

SCHEMA_VERSION = 1
DEFAULT_STORE = "results/perdpp.db"
#: Seconds a claim stays valid without renewal. Workers renew at a third of it.
DEFAULT_LEASE_S = 30.0
#: The longest lease a bench may take (``--lease-s``); a lease ending later than this from now,
#: or claimed later than :data:`CLOCK_SKEW_S` from now, comes from the future (another clock, a bad row).
MAX_LEASE_S = 86400.0
CLOCK_SKEW_S = 60.0
#: The ``last_error`` of a claim handed back by Ctrl-C or SIGTERM: such a cell is left, not failed.
INTERRUPTED = "interrupted"
#: A store (file and write-ahead log) up to this size is checked whole at open with ``PRAGMA quick_check``
#: (about 50 ms for 300 runs of 50 epochs, 22 MB, and 0.4 s for 3,000 runs, 225 MB, with the file in the page
#: cache; a cold read of 225 MB took 2.8 s). A larger one has its claim tables (:data:`CLAIM_TABLES`) checked
#: at open, and a damaged page of its runs, epochs or finals is reported when a read reaches it.
CHECK_MAX_BYTES = 256 * 2**20
CLAIM_TABLES = ("meta", "experiments", "cells", "experiment_cells")
#: How to recover from a damaged store, appended to its one line (``{path}``: the store).
RECOVER = (
    "nothing was written to it; save what can still be read with perdpp export --store {path} --salvage "
    "--jsonl rescue.jsonl.xz and perdpp import rescue.jsonl.xz --store NEW.db (or perdpp import an earlier "
    "export), then use NEW.db"
)

_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE experiments (
    name TEXT PRIMARY KEY,
    source TEXT NOT NULL,
    description TEXT NOT NULL,
    protocol TEXT NOT NULL,
    spec_json TEXT NOT NULL,
    created_at REAL NOT NULL,
    updated_at REAL NOT NULL
);
CREATE TABLE cells (
    cell_key TEXT PRIMARY KEY,
    config_hash TEXT NOT NULL,
    seed INTEGER NOT NULL,
    agent TEXT NOT NULL,
    sampler TEXT NOT NULL,
    map TEXT NOT NULL,
    config_json TEXT NOT NULL,
    state TEXT NOT NULL CHECK (state IN ('pending', 'running', 'done')),
    owner TEXT,
    lease_expires REAL,
    progress REAL NOT NULL DEFAULT 0,
    attempts INTEGER NOT NULL DEFAULT 0,
    last_error TEXT,
    updated_at REAL NOT NULL,
    revision INTEGER NOT NULL DEFAULT 1
);
CREATE INDEX cells_state ON cells (state, config_hash);
CREATE TABLE experiment_cells (
    experiment TEXT NOT NULL REFERENCES experiments (name),
    cell_key TEXT NOT NULL REFERENCES cells (cell_key),
    label TEXT NOT NULL,
    variant TEXT NOT NULL,
    PRIMARY KEY (experiment, cell_key)
);
CREATE TABLE runs (
    run_id INTEGER PRIMARY KEY AUTOINCREMENT,
    cell_key TEXT NOT NULL REFERENCES cells (cell_key),
    superseded INTEGER NOT NULL DEFAULT 0,
    config_hash TEXT NOT NULL,
    config_json TEXT NOT NULL,
    agent TEXT NOT NULL,
    sampler TEXT NOT NULL,
    map TEXT NOT NULL,
    map_digest TEXT NOT NULL,
    seed INTEGER NOT NULL,
    code_version TEXT NOT NULL,
    git_commit TEXT NOT NULL,
    git_dirty INTEGER NOT NULL,
    packages_json TEXT NOT NULL,
    machine_json TEXT NOT NULL,
    worker TEXT NOT NULL,
    group_seeds TEXT NOT NULL,
    finished_at REAL NOT NULL,
    result_json TEXT NOT NULL,
    revision INTEGER NOT NULL DEFAULT 1
);
CREATE UNIQUE INDEX runs_one_live ON runs (cell_key) WHERE superseded = 0;
CREATE INDEX runs_by_config ON runs (config_hash, seed, revision);
CREATE TABLE epochs (
    run_id INTEGER NOT NULL REFERENCES runs (run_id),
    epoch INTEGER NOT NULL,
    success_rate REAL,
    mean_return REAL,
    episodes INTEGER,
    mean_steps REAL,
    epsilon REAL,
    wall_s REAL,
    greedy_success REAL,
    greedy_length REAL,
    greedy_turns REAL,
    extra_json TEXT NOT NULL,
    PRIMARY KEY (run_id, epoch)
);
CREATE TABLE finals (
    run_id INTEGER PRIMARY KEY REFERENCES runs (run_id),
    final_success REAL,
    convergence_epoch INTEGER,
    greedy_success REAL,
    path_length REAL,
    turns REAL,
    best_path_length REAL,
    best_turns REAL,
    optimal_length REAL,
    optimal_turns REAL,
    env_steps INTEGER,
    wall_s REAL,
    steps_per_s REAL
);
"""

EPOCH_COLUMNS = (
    "success_rate",
    "mean_return",
    "episodes",
    "mean_steps",
    "epsilon",
    "wall_s",
    "greedy_success",
    "greedy_length",
    "greedy_turns",
)
FINAL_COLUMNS = (
    "final_success",
    "convergence_epoch",
    "greedy_success",
    "path_length",
    "turns",
    "best_path_length",
    "best_turns",
    "optimal_length",
    "optimal_turns",
    "env_steps",
    "wall_s",
    "steps_per_s",
)


#: Added to a store without them (see the module docstring); the default makes its rows revision 1.
_REVISION_MIGRATION = (
    "ALTER TABLE cells ADD COLUMN revision INTEGER NOT NULL DEFAULT 1",
    "ALTER TABLE runs ADD COLUMN revision INTEGER NOT NULL DEFAULT 1",
    "CREATE INDEX IF NOT EXISTS runs_by_config ON runs (config_hash, seed, revision)",
)


#: A cell row ``c`` that is done: marked done and holding a live run (a done row whose run is gone is not).
_DONE = "(c.state = 'done' AND EXISTS (SELECT 1 FROM runs r WHERE r.cell_key = c.cell_key AND r.superseded = 0))"
#: The state a cell row ``c`` reads as: ``done`` only per :data:`_DONE`, a done row without its run ``pending``,
#: NULL where an outer join found no cell.
_STATE = f"(CASE WHEN c.state IS NULL OR c.state != 'done' THEN c.state WHEN {_DONE} THEN 'done' ELSE 'pending' END)"


def cell_key(config_hash: str, seed: int, revision: int | None = None) -> str:
    """The store's key of a cell: ``<config hash>:<seed>``, then ``@r<revision>`` after revision 1.

    ``revision`` defaults to this code's :data:`~perdpp.bench.revision.RESULTS_REVISION`.
    Revision 1 has no suffix, so its keys are those of a store without revisions.
    """
    rev = _revision.RESULTS_REVISION if revision is None else int(revision)
    if rev < 1:
        raise ValueError(f"results revision must be >= 1, got {rev}")
    return f"{config_hash}:{seed}" if rev == 1 else f"{config_hash}:{seed}@r{rev}"


#: Every table of the schema: a store missing any of them was not made by this code.
TABLES = tuple(m.group(1) for m in re.finditer(r"CREATE TABLE (\w+)", _SCHEMA))


class StoreError(UserError):
    """The file is not a store this code can use (other schema, not SQLite, damaged,
    read-only, full disk, deleted during the run): one line naming the file."""


#: What makes two copies of a cell the same cell (its claim bookkeeping and memberships aside).
#: The fields of a copied cell that are its content (one list for the import and for an archive folder's export).
_CONTENT_KEYS = CONTENT_FIELDS


class CellConflict(StoreError):
    """A copied cell is already done in the store with other results."""


def _fault(path: Path, exc: BaseException) -> StoreError:
    """The one-line ``StoreError`` for an SQLite or OS error on the store at ``path``."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    low = text.lower()
    if isinstance(exc, OSError) and not isinstance(exc, sqlite3.Error):
        if exc.errno == 28:  # ENOSPC
            return StoreError(f"{path}: disk full ({exc.strerror})")
        return StoreError(f"{path}: cannot use the store ({exc.strerror or text})")
    if "readonly" in low or "read-only" in low:
        return StoreError(f"{path}: read-only ({text}); results cannot be recorded there")
    if "full" in low:
        return StoreError(f"{path}: disk full ({text}); free space and rerun the same command to resume")
    if "malformed" in low or "not a database" in low or "corrupt" in low:
        return damaged(path, text)
    if "no such table" in low or "no such column" in low:
        return StoreError(f"{path}: not a complete perdpp results store ({text})")
    if "unable to open" in low:
        return StoreError(f"{path}: cannot open ({text})")
    return StoreError(f"{path}: store error ({text})")


class DamagedStore(StoreError):
    """The store's file (with its write-ahead log) does not read as a sound database."""


def damaged(path: Path, what: str) -> StoreError:
    """The one line of a damaged store: the file, what SQLite found, how to recover."""
    what = " ".join(what.replace("*** in database main ***", "").split())
    if len(what) > 120:
        what = what[:117] + "..."
    return DamagedStore(f"{path}: damaged ({what}); {RECOVER.format(path=path)}")


def integrity_problem(con: sqlite3.Connection, size: int) -> str | None:
    """SQLite's first complaint about the store open on ``con`` (None when it reads as sound).

    The whole file when ``size`` (bytes of file and write-ahead log) is at most
    :data:`CHECK_MAX_BYTES`, else the claim tables only. A check SQLite cannot even
    start raises ``sqlite3.DatabaseError`` (the caller's fault handling names it damaged).
    """
    if size <= CHECK_MAX_BYTES:
        checks = ["PRAGMA quick_check(1)"]
    else:
        have = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        checks = [f'PRAGMA quick_check("{t}")' for t in CLAIM_TABLES if t in have]
    for q in checks:
        rows = [str(r[0]) for r in con.execute(q)]
        if rows != ["ok"]:
            return "; ".join(rows)
    return None


def _store_bytes(path: Path) -> int:
    """Bytes of the store file and its write-ahead log."""
    size = path.stat().st_size
    try:
        size += Path(f"{path}-wal").stat().st_size
    except OSError:
        pass
    return size


_F = TypeVar("_F", bound=Callable[..., Any])


def _guarded(method: _F) -> _F:
    """Run a ``Store`` method under the store's lock, turning SQLite/OS faults into ``StoreError``.

    The lock lets one process's threads (the worker loop and its heartbeat) share one
    connection without interleaving their transactions.
    """

    @functools.wraps(method)
    def wrapper(self: Store, *args: Any, **kwargs: Any) -> Any:
        with self._lock:
            try:
                return method(self, *args, **kwargs)
            except (sqlite3.Error, OSError) as exc:
                raise _fault(self.path, exc) from None

    return wrapper  # type: ignore[return-value]


@dataclass(frozen=True)
class CellRecord:
    """What the store needs to know about a cell before it runs."""

    cell_key: str
    config_hash: str
    seed: int
    agent: str
    sampler: str
    map: str
    config: dict[str, Any]
    label: str = ""
    variant: str = ""
    revision: int = field(default_factory=lambda: _revision.RESULTS_REVISION)  # the one in cell_key


@dataclass(frozen=True)
class Provenance:
    """Where and with what a run was produced; recorded with every run."""

    code_version: str
    git_commit: str
    git_dirty: bool
    packages: dict[str, str] = field(default_factory=dict)
    machine: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ExperimentStatus:
    """Cell counts of one experiment, as ``perdpp status`` shows them."""

    name: str
    done: int
    running: int
    total: int
    failed: int = 0  # left cells whose last attempt failed (they are retried)

    @property
    def left(self) -> int:
        return self.total - self.done - self.running


def new_session() -> str:
    """A random tag naming one bench run; every owner id of that run ends with it."""
    return uuid.uuid4().hex[:12]


def new_owner(session: str | None = None) -> str:
    """A claim owner id ``host:pid:session`` (the pid lets a dead owner be spotted)."""
    return f"{socket.gethostname()}:{os.getpid()}:{session or new_session()}"


def _owner_is_dead_here(owner: str | None) -> bool:
    """True only when ``owner`` was a process on this host that no longer exists.

    Lets a rerun right after ``kill -9`` take over at once instead of waiting
    for the lease. Errs towards "alive": a reused pid just means waiting for
    the lease to expire.
    """
    if not owner:
        return False
    parts = owner.split(":")
    if len(parts) != 3:
        return False
    try:
        pid = int(parts[1])
    except ValueError:
        return False
    return process_gone(parts[0], pid)


def _read_schema_version(path: Path) -> int | None:
    """The schema version of an existing store, read without writing to it."""
    try:
        con = store_files.connect_read_only(path, timeout=30.0)
    except store_files.SidecarProblem as exc:
        raise StoreError(f"{path}: {exc}") from None
    except sqlite3.DatabaseError as exc:
        if "malformed" in str(exc):
            raise _fault(path, exc) from None
        if "not a database" in str(exc):
            raise StoreError(f"{path}: not a perdpp results store ({exc})") from None
        raise StoreError(f"{path}: cannot open as a results store ({exc})") from None
    try:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not tables:
            return None  # a store another process is creating right now: no tables committed yet
        if "meta" not in tables:
            raise StoreError(f"{path}: not a perdpp results store (no meta table)")
        row = con.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    except sqlite3.DatabaseError as exc:
        if "malformed" in str(exc):
            raise _fault(path, exc) from None
        raise StoreError(f"{path}: not a perdpp results store ({exc})") from None
    finally:
        con.close()
    if row is None:
        raise StoreError(f"{path}: not a perdpp results store (no schema version)")
    try:
        version = int(row[0])
    except (TypeError, ValueError):
        raise StoreError(f"{path}: damaged: meta schema_version {row[0]!r} is not a number") from None
    if version == SCHEMA_VERSION:
        missing = [t for t in TABLES if t not in tables]
        if missing:
            raise StoreError(
                f"{path}: not a complete perdpp results store (missing tables "
                f"{', '.join(missing)}); give a new --store file"
            )
    return version


def _check_path(path: Path) -> None:
    """Refuse a store path that can never be a file (a folder, or under a file) in one line."""
    if path.is_dir():
        raise StoreError(f"{path}: is a folder (give a store file, e.g. {DEFAULT_STORE})")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise StoreError(f"{path}: {parent} is not a folder")
            return


#: The tables a copy of a store's done cells is made from (the epochs and finals follow from each run's result).
_COPIED = ("experiments", "experiment_cells", "cells", "runs")
#: Row-by-row reading: rowids per range query, and how many empty ranges past the last row read end a table
#: whose largest rowid cannot be read.
_SALVAGE_CHUNK = 512
_SALVAGE_EMPTY_RUN = 128


@dataclass(frozen=True)
class Salvage:
    """What :meth:`Store.salvage_done_cells` could not read: rows per table (rowids whose lookup failed) and
    the done cells it kept without their cell row."""

    lost: dict[str, int]
    without_cell_row: int
    experiments: list[dict[str, Any]] = field(default_factory=list)  # the experiment rows that could be read

    def line(self, cells: int) -> str:
        """One line for the user: what was saved, what was lost."""
        lost = ", ".join(f"{t} {n}" for t, n in self.lost.items() if n)
        text = f"{cells} done cell(s) saved"
        if lost:
            text += f"; rows that could not be read: {lost} (restore those from an earlier perdpp export --jsonl file)"
        if self.without_cell_row:
            text += f"; {self.without_cell_row} of the saved cells from their run alone (their cell row is lost)"
        return text


def _readable_rows(con: sqlite3.Connection, table: str) -> tuple[list[dict[str, Any]], int]:
    """Every row of ``table`` SQLite can still read (as dicts with ``_rowid_``), and how many rowids it could not:
    whole at once if it can, else by rowid ranges, a failing range halved down to single rowids."""
    q = f'SELECT rowid AS _rowid_, * FROM "{table}"'
    try:
        return [dict(r) for r in con.execute(q + " ORDER BY rowid")], 0
    except sqlite3.DatabaseError:
        pass
    try:
        top = con.execute(f'SELECT max(rowid) FROM "{table}"').fetchone()[0]
    except sqlite3.DatabaseError:
        top = None
    rows: list[dict[str, Any]] = []
    lost = 0

    def read(lo: int, hi: int) -> int:
        """Rows of rowids ``lo..hi`` into ``rows``; returns how many were read."""
        nonlocal lost
        try:
            got = [dict(r) for r in con.execute(q + " WHERE rowid BETWEEN ? AND ? ORDER BY rowid", (lo, hi))]
        except sqlite3.DatabaseError:
            if lo == hi:
                lost += 1
                return 0
            mid = (lo + hi) // 2
            return read(lo, mid) + read(mid + 1, hi)
        rows.extend(got)
        return len(got)

    lo, empty = 1, 0
    while (top is not None and lo <= top) or (top is None and empty < _SALVAGE_EMPTY_RUN):
        n = read(lo, lo + _SALVAGE_CHUNK - 1)
        empty = 0 if n else empty + 1
        lo += _SALVAGE_CHUNK
    return rows, lost


def _join_done(
    tables: Mapping[str, Sequence[Mapping[str, Any]]],
    experiments: Sequence[str] | None,
    copy_of: Callable[[Mapping[str, Any]], dict[str, Any]],
    *,
    orphan_runs: bool = False,
) -> list[dict[str, Any]]:
    """The done cells of ``tables`` (rows of :data:`_COPIED`, in rowid order) as :meth:`Store.done_cells` gives
    them. ``orphan_runs``: a live run whose cell row is missing counts as done (salvage)."""
    order = [e["name"] for e in sorted(tables["experiments"], key=lambda e: (e["created_at"], e["name"]))]
    chosen = order if experiments is None else [n for n in order if n in set(experiments)]
    rank = {n: i for i, n in enumerate(chosen)}
    cells = {c["cell_key"]: c for c in tables["cells"]}
    live = {r["cell_key"]: r for r in tables["runs"] if not r["superseded"]}

    def done(key: str) -> bool:
        c = cells.get(key)
        return key in live and (c["state"] == "done" if c is not None else orphan_runs)

    members: dict[str, list[dict[str, Any]]] = {}
    counts: dict[str, int] = {}
    for r in tables["experiment_cells"]:
        if not done(r["cell_key"]):
            continue
        index = counts.get(r["experiment"], 0)
        counts[r["experiment"]] = index + 1
        if r["experiment"] in rank:
            members.setdefault(r["cell_key"], []).append(
                {"name": r["experiment"], "label": r["label"], "variant": r["variant"], "index": index}
            )
    in_some = {r["cell_key"] for r in tables["experiment_cells"]}
    out = []
    for key, run in live.items():
        if not done(key):
            continue
        mine = members.get(key)
        if mine is None and (experiments is not None or key in in_some):
            continue  # not chosen, or only in experiments not chosen
        c = cells.get(key)
        claim = (
            {"claim_owner": c["owner"], "claim_attempts": c["attempts"], "claim_progress": c["progress"]}
            | {"claim_updated_at": c["updated_at"]}
            if c is not None
            else {"claim_owner": None, "claim_attempts": 1, "claim_progress": 1.0}
            | {"claim_updated_at": run["finished_at"]}
        )
        d = copy_of({**run, **claim})
        d["experiments"] = sorted(mine or [], key=lambda m: (rank[m["name"]], m["index"]))
        out.append(d)

    def position(d: dict[str, Any]) -> tuple[Any, ...]:
        first = d["experiments"][0] if d["experiments"] else None
        return (0, rank[first["name"]], first["index"], "") if first else (1, 0, 0, d["cell_key"])

    return sorted(out, key=position)


class Store:
    """A results store on one SQLite file. One per process/thread.

    Opening an existing store runs :func:`integrity_problem` on it (``check``; off only for
    reading what a damaged store still holds) and raises :class:`StoreError` before any
    write when it finds damage.
    """

    def __init__(
        self, path: str | os.PathLike[str], *, create: bool = True, check: bool = True, read_only: bool = False
    ) -> None:
        self.path = Path(path)
        self._lock = threading.RLock()
        _check_path(self.path)
        try:
            self._open(create, check, read_only)
        except DamagedStore:
            # A write-ahead log left by a file this one replaced reads as damage; the file alone may be sound.
            if not (self.path.is_file() and store_files.has_log(self.path) and store_files.sound_alone(self.path)):
                raise
            self._set_log_aside("the file alone is sound")
            self._open(create, check, read_only)

    def _set_log_aside(self, why: str) -> None:
        """Rename a write-ahead log that is not this file's (and its index) out of the way, with one line."""
        try:
            moved = store_files.set_aside(self.path)
        except OSError as exc:
            raise StoreError(
                f"{self.path}: its write-ahead log does not fit the file ({why}) and cannot be set aside "
                f"({exc.strerror or exc}); move {self.path.name}-wal and -shm away while no process uses the store"
            ) from None
        print(
            f"perdpp: {self.path}: its write-ahead log does not fit the file (left by a file this one replaced: "
            f"{why}); set aside as {', '.join(m.name for m in moved)}, the store reads as its file holds",
            file=sys.stderr,
        )

    def _check_identity(self) -> None:
        """Set aside a write-ahead log written for another store file (its store id is not the file's)."""
        mine = store_files.file_store_id(self.path)
        if mine is None:
            return
        try:
            con = store_files.connect_read_only(self.path, timeout=30.0)
        except (store_files.SidecarProblem, sqlite3.Error):
            return  # the opening below says what is wrong
        try:
            row = con.execute("SELECT value FROM meta WHERE key = 'store_id'").fetchone()
        except sqlite3.Error:
            return
        finally:
            con.close()
        if row is not None and row[0] != mine:
            self._set_log_aside(f"the log is store {row[0][:8]}'s, the file store {mine[:8]}")

    def _open(self, create: bool, check: bool, read_only: bool) -> None:
        """Open the connection (see :class:`Store`); ``read_only`` never writes, even the journal mode."""
        exists = self.path.exists() and self.path.stat().st_size > 0
        if exists:
            version = _read_schema_version(self.path)
            if version is None:
                exists = False  # empty SQLite file: finish creating it below, under the write lock
            elif version != SCHEMA_VERSION:
                raise StoreError(
                    f"{self.path}: store has schema version {version}, this perdpp reads version "
                    f"{SCHEMA_VERSION}; use a new --store file (the old one was left untouched)"
                )
        if not exists and not create:
            raise StoreError(f"{self.path}: no such results store")
        if exists and store_files.has_log(self.path):
            self._check_identity()  # before any connection that could write: its closing would fold the log
        if exists and check:
            self._check_log(read_only)
        try:
            if read_only:
                self._con = store_files.connect_read_only(self.path, timeout=60.0)
                self._con.isolation_level = None
            else:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                if exists:
                    store_files.fix_modes(self.path)
                # Autocommit mode: transactions are opened explicitly with BEGIN IMMEDIATE.
                self._con = sqlite3.connect(
                    store_files.uri(self.path), uri=True, timeout=60.0, isolation_level=None, check_same_thread=False
                )
            self._con.row_factory = sqlite3.Row
            self._con.execute("PRAGMA busy_timeout = 60000")
            if exists and check:
                problem = integrity_problem(self._con, _store_bytes(self.path))
                if problem is not None:
                    self._con.close()
                    raise damaged(self.path, problem)
            if read_only:
                self._identity = self._file_identity()
                self._revisioned = "revision" in self._columns("cells")
                return
            self._con.execute("PRAGMA journal_mode = WAL")
            self._con.execute("PRAGMA foreign_keys = ON")
            self._identity = self._file_identity()
            if not exists:
                with self._write() as con:
                    # Another process may have created it between our check and here.
                    if con.execute("SELECT name FROM sqlite_master WHERE name = 'meta'").fetchone() is None:
                        for stmt in _SCHEMA.split(";"):
                            if stmt.strip():
                                con.execute(stmt)
                        con.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
                        con.execute("INSERT INTO meta VALUES ('created_at', ?)", (repr(time.time()),))
                        con.execute("INSERT INTO meta VALUES ('store_id', ?)", (uuid.uuid4().hex,))
            self._add_store_id()
            if create:
                self._add_revision_columns()
            self._revisioned = "revision" in self._columns("cells")
        except store_files.SidecarProblem as exc:
            raise StoreError(f"{self.path}: {exc}") from None
        except (sqlite3.Error, OSError) as exc:
            raise _fault(self.path, exc) from None

    def _check_log(self, read_only: bool) -> None:
        """Committed transactions after a damaged frame of the write-ahead log, which SQLite drops without a word
        (:mod:`..wal_scan`): one warning line when reading, a refusal before writing (a write would reset the
        log and lose them for good). Two scans must agree, so a log another process is appending to at that
        moment is not mistaken for a damaged one."""
        wal = store_files.sidecar(self.path, "-wal")
        first = wal_scan.scan(wal)
        if first is None or not first.lost_commits:
            return
        time.sleep(0.1)
        again = wal_scan.scan(wal)
        if again is None or again.lost_commits != first.lost_commits:
            return
        what = (
            f"{wal.name}: {first.lost_commits} committed transaction(s) lie after a damaged frame, and SQLite "
            "reads the store without them"
        )
        if read_only:
            print(f"perdpp: {self.path}: {what}; read as of before the damage", file=sys.stderr)
            return
        raise StoreError(f"{self.path}: damaged ({what}); {RECOVER.format(path=self.path)}")

    def _add_store_id(self) -> None:
        """Give a store made without one its random id (``meta.store_id``)."""
        if self._con.execute("SELECT 1 FROM meta WHERE key = 'store_id'").fetchone() is not None:
            return
        with self._write() as con:
            con.execute("INSERT OR IGNORE INTO meta VALUES ('store_id', ?)", (uuid.uuid4().hex,))

    def _columns(self, table: str) -> set[str]:
        return {r[1] for r in self._con.execute(f'PRAGMA table_info("{table}")')}

    def _add_revision_columns(self) -> None:
        """Give a store without ``revision`` columns its columns (under the write lock: one process adds them)."""
        if "revision" in self._columns("cells"):
            return
        with self._write() as con:
            if "revision" not in self._columns("cells"):
                for stmt in _REVISION_MIGRATION:
                    con.execute(stmt)

    def _file_identity(self) -> tuple[int, int]:
        st = os.stat(self.path)
        return st.st_dev, st.st_ino

    def check_file(self) -> None:
        """``StoreError`` when the file at ``path`` is no longer the one this store opened.

        SQLite keeps writing to a deleted file's inode, and a new file at the path would
        get this connection's write-ahead log; either way the results would be lost.
        """
        try:
            same = self._file_identity() == self._identity
        except FileNotFoundError:
            raise StoreError(
                f"{self.path}: the store was deleted during the run; the cells it held are gone "
                f"with it (rerun to start a new store)"
            ) from None
        if not same:
            raise StoreError(
                f"{self.path}: the store file was replaced during the run; stopping rather than "
                f"writing into another file"
            )

    @_guarded
    def close(self) -> None:
        self._con.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """One IMMEDIATE transaction: the write lock is taken up front, so two
        claimers can never both read a cell as free and both take it."""
        con = self._con
        self.check_file()
        con.execute("BEGIN IMMEDIATE")
        try:
            yield con
        except BaseException:
            if con.in_transaction:  # SQLite rolls back by itself on some errors (a full disk)
                con.execute("ROLLBACK")
            raise
        else:
            # Every transaction rewrites the row holding the store's id, so its write-ahead log always holds the
            # page with it: a log beside another file is then told apart (store_files.file_store_id).
            con.execute("UPDATE meta SET value = value WHERE key = 'store_id'")
            con.execute("COMMIT")

    # -- experiments and cells -------------------------------------------------

    @_guarded
    def register_experiment(
        self,
        name: str,
        cells: Sequence[CellRecord],
        *,
        source: str,
        description: str = "",
        protocol: str = "",
        spec: dict[str, Any] | None = None,
    ) -> int:
        """Record an experiment and its cells (idempotent: existing cells keep their state). The experiment is the
        grid as registered last: returns how many done cells it held that this registration leaves out (they stay
        in the store, and a later registration that names them again gets them back)."""
        now = time.time()
        keep = {c.cell_key for c in cells}
        with self._write() as con:
            before = con.execute(
                f"SELECT ec.cell_key FROM experiment_cells ec JOIN cells c ON c.cell_key = ec.cell_key "
                f"WHERE ec.experiment = ? AND c.state = 'done' AND {_DONE}",
                (name,),
            ).fetchall()
            con.execute(
                "INSERT INTO experiments VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (name) DO UPDATE SET "
                "source = excluded.source, description = excluded.description, protocol = excluded.protocol, "
                "spec_json = excluded.spec_json, updated_at = excluded.updated_at",
                (name, source, description, protocol, json.dumps(spec or {}), now, now),  # sweep order kept
            )
            con.execute("DELETE FROM experiment_cells WHERE experiment = ?", (name,))
            for c in cells:
                con.execute(
                    "INSERT INTO cells (cell_key, config_hash, seed, agent, sampler, map, config_json, state, "
                    "updated_at, revision) VALUES (?, ?, ?, ?, ?, ?, ?, 'pending', ?, ?) "
                    "ON CONFLICT (cell_key) DO NOTHING",
                    (
                        c.cell_key,
                        c.config_hash,
                        c.seed,
                        c.agent,
                        c.sampler,
                        c.map,
                        json.dumps(c.config, sort_keys=True),
                        now,
                        int(c.revision),
                    ),
                )
                con.execute(
                    "INSERT INTO experiment_cells VALUES (?, ?, ?, ?)",
                    (name, c.cell_key, c.label or c.agent, c.variant),
                )
            con.execute(
                "UPDATE cells AS c SET state = 'pending', owner = NULL, lease_expires = NULL, updated_at = ? "
                f"WHERE c.state = 'done' AND NOT {_DONE} AND c.cell_key IN "
                "(SELECT cell_key FROM experiment_cells WHERE experiment = ?)",
                (now, name),
            )
        return sum(1 for (k,) in before if k not in keep)

    @_guarded
    def reset_cells(self, cell_keys: Iterable[str]) -> int:
        """``--fresh``: supersede earlier runs of these cells and mark them pending."""
        keys = list(cell_keys)
        with self._write() as con:
            for k in keys:
                con.execute("UPDATE runs SET superseded = 1 WHERE cell_key = ? AND superseded = 0", (k,))
                con.execute(
                    "UPDATE cells SET state = 'pending', owner = NULL, lease_expires = NULL, "
                    "updated_at = ? WHERE cell_key = ?",
                    (time.time(), k),
                )
        return len(keys)

    @_guarded
    def stale_cells(self, map_digests: Mapping[str, str]) -> list[str]:
        """Done cells whose live run was trained on another version of its map.

        ``map_digests`` maps cell key -> the digest of the map that cell names
        now. A map is named in the config (``env.map``), so editing a map file
        keeps the cell key; this is what keeps a rerun from reusing results of
        the old map.
        """
        stale = []
        for key, digest in map_digests.items():
            row = self._con.execute(
                "SELECT r.map_digest FROM runs r JOIN cells c ON c.cell_key = r.cell_key "
                "WHERE r.cell_key = ? AND r.superseded = 0 AND c.state = 'done'",
                (key,),
            ).fetchone()
            if row is not None and row[0] != digest:
                stale.append(key)
        return stale

    @_guarded
    def running_progress(self, cell_keys: Iterable[str]) -> float:
        """Sum of the reported progress (0..1) of the given cells now running."""
        keys = list(cell_keys)
        total = 0.0
        for i in range(0, len(keys), 500):
            chunk = keys[i : i + 500]
            q = (
                f"SELECT COALESCE(SUM(progress), 0) FROM cells WHERE state = 'running' "
                f"AND cell_key IN ({','.join('?' * len(chunk))})"
            )
            total += float(self._con.execute(q, chunk).fetchone()[0])
        return total

    @_guarded
    def cell_states(self, cell_keys: Iterable[str]) -> dict[str, str]:
        """State of each given cell (``pending``/``running``/``done``; done only with its live run)."""
        keys = list(cell_keys)
        out: dict[str, str] = {}
        for i in range(0, len(keys), 500):
            chunk = keys[i : i + 500]
            q = (
                f"SELECT c.cell_key AS cell_key, {_STATE} AS state FROM cells c "
                f"WHERE c.cell_key IN ({','.join('?' * len(chunk))})"
            )
            out.update({r["cell_key"]: r["state"] for r in self._con.execute(q, chunk)})
        return out

    # -- claims ----------------------------------------------------------------

    @_guarded
    def claim(self, owner: str, cell_keys: Sequence[str], lease_s: float = DEFAULT_LEASE_S) -> list[str]:
        """Atomically claim those of ``cell_keys`` that are free.

        Free means pending (a done row without its run included), or running under a
        lease that expired or an owner that died on this host. Returns the keys now held by ``owner``.
        """
        if not cell_keys:
            return []
        now = time.time()
        with self._write() as con:
            q = (
                f"SELECT c.cell_key AS cell_key, {_STATE} AS state, c.owner AS owner, "
                f"c.lease_expires AS lease_expires FROM cells c WHERE c.cell_key IN ({','.join('?' * len(cell_keys))})"
            )
            rows = {r["cell_key"]: r for r in con.execute(q, list(cell_keys))}
            got = []
            for key in cell_keys:
                r = rows.get(key)
                if r is None or r["state"] == "done":
                    continue
                if r["state"] == "running" and r["owner"] != owner:
                    expired = r["lease_expires"] is not None and r["lease_expires"] < now
                    if not expired and not _owner_is_dead_here(r["owner"]):
                        continue
                con.execute(
                    "UPDATE cells SET state = 'running', owner = ?, lease_expires = ?, progress = 0, "
                    "attempts = attempts + 1, updated_at = ? WHERE cell_key = ?",
                    (owner, now + lease_s, now, key),
                )
                got.append(key)
        return got

    @_guarded
    def renew(
        self, owner: str, cell_keys: Sequence[str], lease_s: float = DEFAULT_LEASE_S, progress: float | None = None
    ) -> int:
        """Extend ``owner``'s leases on the cells it still holds; returns how many.

        ``progress`` (0..1, the share of the group's training done) is stored
        with the lease so progress bars elsewhere can estimate time left.
        """
        if not cell_keys:
            return 0
        now = time.time()
        frac = None if progress is None else min(1.0, max(0.0, float(progress)))
        with self._write() as con:
            cur = con.execute(
                f"UPDATE cells SET lease_expires = ?, progress = COALESCE(?, progress) WHERE owner = ? "
                f"AND state = 'running' AND cell_key IN ({','.join('?' * len(cell_keys))})",
                [now + lease_s, frac, owner, *cell_keys],
            )
            return cur.rowcount

    @_guarded
    def release(self, owner: str, cell_keys: Sequence[str], error: str | None = None) -> None:
        """Give claims back (the run failed or was interrupted), noting the error."""
        if not cell_keys:
            return
        with self._write() as con:
            con.execute(
                f"UPDATE cells SET state = 'pending', owner = NULL, lease_expires = NULL, last_error = ?, "
                f"updated_at = ? WHERE owner = ? AND state = 'running' "
                f"AND cell_key IN ({','.join('?' * len(cell_keys))})",
                [error, time.time(), owner, *cell_keys],
            )

    @_guarded
    def foreign_leases(self, cell_keys: Iterable[str]) -> list[dict[str, Any]]:
        """The live claims on the given cells that this host cannot vouch for, in key order.

        Each dict: ``cell_key``, ``owner``, ``host``, ``lease_expires``, ``claimed_at`` and
        ``why``: ``"future"`` when the lease ends more than :data:`MAX_LEASE_S` (plus
        :data:`CLOCK_SKEW_S`) from now or the claim was taken more than :data:`CLOCK_SKEW_S`
        ahead of this clock (no bench of this code waits that out), else ``"host"`` for an
        owner on another host (a bench there, or one gone whose lease will run out). Claims
        of this host's live processes with a lease in range, expired leases and claims of
        dead local processes (free to take) are not listed.
        """
        keys = list(cell_keys)
        now = time.time()
        here = socket.gethostname()
        out = []
        for i in range(0, len(keys), 500):
            chunk = keys[i : i + 500]
            q = (
                "SELECT cell_key, owner, lease_expires, updated_at FROM cells WHERE state = 'running' "
                f"AND lease_expires >= ? AND cell_key IN ({','.join('?' * len(chunk))})"
            )
            for r in self._con.execute(q, [now, *chunk]):
                owner = str(r["owner"] or "")
                host = owner.split(":")[0] if owner.count(":") == 2 else ""
                future = r["lease_expires"] > now + MAX_LEASE_S + CLOCK_SKEW_S or r["updated_at"] > now + CLOCK_SKEW_S
                if future:
                    why = "future"
                elif host != here:
                    why = "host"
                else:
                    continue
                out.append(
                    {
                        "cell_key": r["cell_key"],
                        "owner": owner,
                        "host": host,
                        "lease_expires": float(r["lease_expires"]),
                        "claimed_at": float(r["updated_at"]),
                        "why": why,
                    }
                )
        return sorted(out, key=lambda d: d["cell_key"])

    @_guarded
    def clear_leases(self, cell_keys: Iterable[str]) -> int:
        """Hand back the :meth:`foreign_leases` claims on the given cells (pending, no error); returns how many.

        A bench still running elsewhere that finishes such a cell commits it as usual
        (a cell is stored once); it only loses the claim.
        """
        held = [d["cell_key"] for d in self.foreign_leases(cell_keys)]
        with self._write() as con:
            for i in range(0, len(held), 500):
                chunk = held[i : i + 500]
                con.execute(
                    "UPDATE cells SET state = 'pending', owner = NULL, lease_expires = NULL, updated_at = ? "
                    f"WHERE state = 'running' AND cell_key IN ({','.join('?' * len(chunk))})",
                    [time.time(), *chunk],
                )
        return len(held)

    # -- results ---------------------------------------------------------------

    @_guarded
    def commit_result(
        self,
        owner: str,
        cell_key: str,
        result: dict[str, Any],
        provenance: Provenance,
        *,
        group_seeds: Sequence[int] = (),
    ) -> bool:
        """Store one finished cell in one transaction and mark it done.

        Returns False (and stores nothing) when the cell is already done: a
        worker that lost its lease and finished anyway must not duplicate it.
        """
        with self._write() as con:
            row = con.execute(
                f"SELECT c.*, {_STATE} AS done_state FROM cells c WHERE c.cell_key = ?", (cell_key,)
            ).fetchone()
            if row is None:
                raise KeyError(f"unknown cell {cell_key}")
            if row["done_state"] == "done":
                return False
            _insert_run(
                con,
                {
                    "cell_key": cell_key,
                    "config_hash": row["config_hash"],
                    "config_json": row["config_json"],
                    "agent": row["agent"],
                    "sampler": row["sampler"],
                    "map": row["map"],
                    "map_digest": str(result.get("map_digest", "")),
                    "seed": row["seed"],
                    "code_version": provenance.code_version,
                    "git_commit": provenance.git_commit,
                    "git_dirty": int(provenance.git_dirty),
                    "packages_json": json.dumps(provenance.packages, sort_keys=True),
                    "machine_json": json.dumps(provenance.machine, sort_keys=True),
                    "worker": owner,
                    "group_seeds": ",".join(str(s) for s in group_seeds),
                    "finished_at": time.time(),
                    "result_json": json.dumps(result, sort_keys=True, default=_json_default),
                    "revision": row["revision"],
                },
                result,
            )
            con.execute(
                "UPDATE cells SET state = 'done', owner = ?, lease_expires = NULL, last_error = NULL, "
                "updated_at = ? WHERE cell_key = ?",
                (owner, time.time(), cell_key),
            )
        return True

    # -- copies of cells (perdpp export --jsonl / perdpp import) ---------------

    #: One done cell's live run with its cell row's claim fields (the row :meth:`_copy_of` reads).
    _COPY_QUERY = (
        "SELECT r.*, c.owner AS claim_owner, c.attempts AS claim_attempts, c.progress AS claim_progress, "
        "c.updated_at AS claim_updated_at FROM cells c JOIN runs r ON r.cell_key = c.cell_key "
        "AND r.superseded = 0 WHERE c.state = 'done'"
    )

    def _copy_of(self, row: Mapping[str, Any]) -> dict[str, Any]:
        """A done cell's live run joined with its cell row's claim fields, as :meth:`done_cells` describes one."""
        return {
            "cell_key": row["cell_key"],
            "run_id": int(row["run_id"]),
            "config_hash": row["config_hash"],
            "seed": int(row["seed"]),
            "revision": int(row["revision"] or 1) if "revision" in row else 1,
            "agent": row["agent"],
            "sampler": row["sampler"],
            "map": row["map"],
            "map_digest": row["map_digest"],
            "config": json.loads(row["config_json"]),
            "result": json.loads(row["result_json"]),
            "run": {
                "code_version": row["code_version"],
                "git_commit": row["git_commit"],
                "git_dirty": bool(row["git_dirty"]),
                "packages": json.loads(row["packages_json"]),
                "machine": json.loads(row["machine_json"]),
                "worker": row["worker"],
                "group_seeds": row["group_seeds"],
                "finished_at": row["finished_at"],
            },
            "claim": {
                "owner": row["claim_owner"],
                "attempts": int(row["claim_attempts"]),
                "progress": row["claim_progress"],
                "updated_at": row["claim_updated_at"],
            },
        }

    @_guarded
    def done_cells(self, experiments: Sequence[str] | None = None) -> list[dict[str, Any]]:
        """Every done cell with its live run, as plain JSON data: what rebuilds it in another store.

        Each dict: the cell's ``cell_key``, ``run_id`` (this store's id of its run), ``config_hash``,
        ``seed``, ``revision``, ``agent``, ``sampler``, ``map``, ``map_digest``, ``config`` and
        ``result`` (curve included), ``run`` (provenance, worker, group seeds, finish time),
        ``claim`` (the bookkeeping of the cell row) and ``experiments``: ``{name, label, variant,
        index}`` per experiment it belongs to, ``index`` counting that experiment's done cells in
        grid order from 0.

        With ``experiments``, the done cells of those experiments only (and only their
        memberships); without, every done cell, those of no experiment last. Order: by the
        first experiment a cell belongs to (the store's experiment order), then grid order;
        cells of no experiment by key. The same store gives the same list.
        """
        tables = {t: list(self._con.execute(f'SELECT rowid AS _rowid_, * FROM "{t}" ORDER BY rowid')) for t in _COPIED}
        return _join_done(tables, experiments, self._copy_of)

    @_guarded
    def salvage_done_cells(self, experiments: Sequence[str] | None = None) -> tuple[list[dict[str, Any]], Salvage]:
        """:meth:`done_cells` of a damaged store, read row by row: every row SQLite can still read of the tables
        a copy needs, and what could not be read. A live run whose cell row is lost is a done cell still (a run is
        written only when its cell is done), with the claim bookkeeping of its finish."""
        tables, lost = {}, {}
        for t in _COPIED:
            tables[t], lost[t] = _readable_rows(self._con, t)
        cells = _join_done(tables, experiments, self._copy_of, orphan_runs=True)
        rows = sorted(tables["experiments"], key=lambda e: (e["created_at"], e["name"]))
        have = {c["cell_key"] for c in tables["cells"]}
        return cells, Salvage(lost, sum(1 for c in cells if c["cell_key"] not in have), rows)

    @_guarded
    def import_cells(
        self,
        experiments: Sequence[Mapping[str, Any]],
        cells: Sequence[tuple[str, Mapping[str, Any]]],
        *,
        replace: bool = False,
    ) -> dict[str, int]:
        """Add copies of done cells (:meth:`done_cells`' dicts) in one transaction: all or none.

        ``experiments`` are experiment rows (``name``, ``source``, ``description``,
        ``protocol``, ``spec_json``, ``created_at``, ``updated_at``): one missing here is
        created; one present is left as it is. ``cells`` pairs each copy with where it
        came from (``file:line``), named in the error when it cannot go in.

        A cell already done here with the same content (config, map digest, result and run
        provenance) is skipped. One done here with other content raises
        :class:`CellConflict`, or with ``replace`` has its run superseded by the copy (as
        ``--fresh`` supersedes it). A cell known here but not done (pending, or claimed by
        a worker, who then finds it done and stores nothing) takes the copy's run.
        Memberships missing here are added after the experiment's cells, in the copy's order.
        Runs go in in the order of their ``run_id`` and keep it where it is free here.
        Returns the counts ``imported``, ``present`` and ``replaced``.
        """
        counts = {"imported": 0, "present": 0, "replaced": 0}
        with self._write() as con:
            for e in experiments:
                con.execute(
                    "INSERT INTO experiments VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (name) DO NOTHING",
                    (
                        e["name"],
                        e["source"],
                        e["description"],
                        e["protocol"],
                        e["spec_json"],
                        e["created_at"],
                        e["updated_at"],
                    ),
                )
            joins: dict[str, list[tuple[int, str, str, str]]] = {}
            runs: dict[str, Mapping[str, Any]] = {}  # key -> the copy whose run goes in
            for where, c in cells:  # cell rows in the copy's (grid) order
                for m in c["experiments"]:
                    joins.setdefault(m["name"], []).append((int(m["index"]), c["cell_key"], m["label"], m["variant"]))
                if c["cell_key"] in runs:  # the same cell twice in these files
                    if all(_same(k, runs[c["cell_key"]][k], c[k]) for k in _CONTENT_KEYS):
                        counts["present"] += 1
                        continue
                    raise CellConflict(
                        f"{where}: cell {c['cell_key']} comes twice in these files with other "
                        f"results; import the files one at a time (--replace for the later one)"
                    )
                row = con.execute(self._COPY_QUERY + " AND c.cell_key = ?", (c["cell_key"],)).fetchone()
                if row is not None:
                    here = self._copy_of(dict(row))
                    differ = [k for k in _CONTENT_KEYS if not _same(k, here[k], c[k])]
                    if not differ:
                        counts["present"] += 1
                        continue
                    if not replace:
                        raise CellConflict(
                            f"{where}: cell {c['cell_key']} is already in {self.path} with other "
                            f"{', '.join(differ)} (stored run finished at {here['run']['finished_at']}); "
                            f"--replace supersedes the stored run, or leave this file out"
                        )
                    con.execute(
                        "UPDATE runs SET superseded = 1 WHERE cell_key = ? AND superseded = 0", (c["cell_key"],)
                    )
                    counts["replaced"] += 1
                else:
                    counts["imported"] += 1
                claim = c["claim"]
                con.execute(
                    "INSERT INTO cells (cell_key, config_hash, seed, agent, sampler, map, config_json, state, owner, "
                    "lease_expires, progress, attempts, last_error, updated_at, revision) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, 'done', ?, NULL, ?, ?, NULL, ?, ?) ON CONFLICT (cell_key) DO UPDATE "
                    "SET state = 'done', owner = excluded.owner, lease_expires = NULL, progress = excluded.progress, "
                    "attempts = excluded.attempts, last_error = NULL, updated_at = excluded.updated_at",
                    (
                        c["cell_key"],
                        c["config_hash"],
                        c["seed"],
                        c["agent"],
                        c["sampler"],
                        c["map"],
                        json.dumps(c["config"], sort_keys=True),
                        claim["owner"],
                        claim["progress"],
                        claim["attempts"],
                        claim["updated_at"],
                        c["revision"],
                    ),
                )
                runs[c["cell_key"]] = c
            # Runs in their own order, so run ids and the order of the runs, epochs and finals rows
            # come out as in the store that was copied.
            for c in sorted(runs.values(), key=lambda r: int(r.get("run_id", 0))):
                run = c["run"]
                _insert_run(
                    con,
                    {
                        "cell_key": c["cell_key"],
                        "config_hash": c["config_hash"],
                        "config_json": json.dumps(c["config"], sort_keys=True),
                        "agent": c["agent"],
                        "sampler": c["sampler"],
                        "map": c["map"],
                        "map_digest": c["map_digest"],
                        "seed": c["seed"],
                        "code_version": run["code_version"],
                        "git_commit": run["git_commit"],
                        "git_dirty": int(bool(run["git_dirty"])),
                        "packages_json": json.dumps(run["packages"], sort_keys=True),
                        "machine_json": json.dumps(run["machine"], sort_keys=True),
                        "worker": run["worker"],
                        "group_seeds": run["group_seeds"],
                        "finished_at": run["finished_at"],
                        "result_json": json.dumps(c["result"], sort_keys=True, default=_json_default),
                        "revision": c["revision"],
                    },
                    c["result"],
                    run_id=c.get("run_id"),
                )
            for name, rows in joins.items():
                for _, key, label, variant in sorted(rows):
                    con.execute(
                        "INSERT INTO experiment_cells VALUES (?, ?, ?, ?) ON CONFLICT DO NOTHING",
                        (name, key, label, variant),
                    )
        return counts

    # -- reading ---------------------------------------------------------------

    @_guarded
    def experiments(self) -> list[dict[str, Any]]:
        """Every experiment's row, oldest first."""
        return [dict(r) for r in self._con.execute("SELECT * FROM experiments ORDER BY created_at, name")]

    @_guarded
    def status(self) -> list[ExperimentStatus]:
        """Done / running / failed / total cells per experiment.

        Done counts cells with their live run (a done row whose run is missing is left).
        Failed counts cells left after a failed attempt (``last_error`` set, other than
        :data:`INTERRUPTED`: a Ctrl-C or SIGTERM hands cells back as left). Running counts
        claims with a live lease whose owner is not a dead process on this host, so a killed
        bench's cells show as left.
        """
        now = time.time()
        rows = self._con.execute(
            f"SELECT e.name AS name, {_STATE} AS state, c.owner AS owner, c.lease_expires AS lease, "
            "c.last_error AS last_error "
            "FROM experiments e LEFT JOIN experiment_cells ec ON ec.experiment = e.name "
            "LEFT JOIN cells c ON c.cell_key = ec.cell_key ORDER BY e.created_at, e.name"
        )
        counts: dict[str, list[int]] = {}
        dead: dict[str, bool] = {}
        for r in rows:
            c = counts.setdefault(r["name"], [0, 0, 0, 0])
            if r["state"] is None:
                continue
            c[2] += 1
            if r["state"] == "done":
                c[0] += 1
            elif r["state"] == "running" and r["lease"] is not None and r["lease"] >= now:
                owner = r["owner"]
                if owner not in dead:
                    dead[owner] = _owner_is_dead_here(owner)
                c[1] += 0 if dead[owner] else 1
            if r["state"] == "pending" and r["last_error"] not in (None, INTERRUPTED):
                c[3] += 1
        return [ExperimentStatus(name, d, run, tot, failed) for name, (d, run, tot, failed) in counts.items()]

    @_guarded
    def runs(self, experiment: str | None = None) -> list[dict[str, Any]]:
        """Live (not superseded) runs, with the experiment's label and variant.

        With ``experiment``, one run per cell of the experiment, in its grid
        order (row, map, variant, seed as the grid crossed them): the cell's own
        run, or for a cell with none, the run of the newest older results
        revision of the same config hash and seed (see the module docstring).
        Without, every live run in commit order.

        Each dict has the run's columns, ``config`` and ``result`` decoded,
        ``revision`` (1 where the store records none), and ``label``/``variant``
        when ``experiment`` is given.
        """
        if experiment is None:
            q = "SELECT r.*, '' AS label, '' AS variant FROM runs r WHERE r.superseded = 0 ORDER BY r.run_id"
            rows = self._con.execute(q)
        elif not self._revisioned:
            q = (
                "SELECT r.*, ec.label AS label, ec.variant AS variant FROM runs r "
                "JOIN experiment_cells ec ON ec.cell_key = r.cell_key "
                "WHERE ec.experiment = ? AND r.superseded = 0 ORDER BY ec.rowid"
            )
            rows = self._con.execute(q, (experiment,))
        else:
            q = (
                "SELECT r.*, ec.label AS label, ec.variant AS variant FROM experiment_cells ec "
                "JOIN cells c ON c.cell_key = ec.cell_key "
                "JOIN runs r ON r.run_id = COALESCE("
                "(SELECT o.run_id FROM runs o WHERE o.cell_key = c.cell_key AND o.superseded = 0), "
                "(SELECT o.run_id FROM runs o WHERE o.config_hash = c.config_hash AND o.seed = c.seed "
                "AND o.revision < c.revision AND o.superseded = 0 ORDER BY o.revision DESC LIMIT 1)) "
                "WHERE ec.experiment = ? ORDER BY ec.rowid"
            )
            rows = self._con.execute(q, (experiment,))
        out = []
        for r in rows:
            d = dict(r)
            d["config"] = json.loads(d.pop("config_json"))
            d["result"] = json.loads(d.pop("result_json"))
            d["packages"] = json.loads(d.pop("packages_json"))
            d["machine"] = json.loads(d.pop("machine_json"))
            d["git_dirty"] = bool(d["git_dirty"])
            d["revision"] = int(d.get("revision") or 1)
            out.append(d)
        return out

    @_guarded
    def cells_not_done(self, experiment: str) -> list[dict[str, Any]]:
        """The experiment's cells without a finished run: ``label``, ``variant``, ``map``, ``seed``, grid order."""
        q = (
            "SELECT ec.label AS label, ec.variant AS variant, c.map AS map, c.seed AS seed FROM experiment_cells ec "
            f"JOIN cells c ON c.cell_key = ec.cell_key WHERE ec.experiment = ? AND NOT {_DONE} ORDER BY ec.rowid"
        )
        return [dict(r) for r in self._con.execute(q, (experiment,))]

    @_guarded
    def count_runs(self, cell_key: str | None = None, *, live_only: bool = True) -> int:
        """Number of stored runs (of one cell, or all)."""
        q = "SELECT COUNT(*) FROM runs WHERE 1 = 1"
        args: list[Any] = []
        if live_only:
            q += " AND superseded = 0"
        if cell_key is not None:
            q += " AND cell_key = ?"
            args.append(cell_key)
        return int(self._con.execute(q, args).fetchone()[0])

    @_guarded
    def count_session_runs(self, session: str) -> int:
        """Live runs committed by owners of one bench session (see :func:`new_owner`)."""
        q = "SELECT COUNT(*) FROM runs WHERE superseded = 0 AND worker LIKE ?"
        return int(self._con.execute(q, (f"%:{session}",)).fetchone()[0])

    @_guarded
    def table_names(self) -> list[str]:
        """The store's tables, in schema order (for export)."""
        return [
            r[0]
            for r in self._con.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%' ORDER BY rowid"
            )
        ]

    @_guarded
    def iter_table(self, name: str) -> tuple[list[str], Iterator[sqlite3.Row]]:
        """Column names and rows of one table (``name`` must be a store table)."""
        if name not in self.table_names():
            raise KeyError(name)
        cur = self._con.execute(f'SELECT * FROM "{name}"')
        return [d[0] for d in cur.description], self._rows(cur)

    def _rows(self, cur: sqlite3.Cursor) -> Iterator[sqlite3.Row]:
        """A cursor's rows, read lazily, with a damaged page still one ``StoreError``."""
        try:
            yield from cur
        except sqlite3.Error as exc:
            raise _fault(self.path, exc) from None


_RUN_COLUMNS = (
    "cell_key",
    "config_hash",
    "config_json",
    "agent",
    "sampler",
    "map",
    "map_digest",
    "seed",
    "code_version",
    "git_commit",
    "git_dirty",
    "packages_json",
    "machine_json",
    "worker",
    "group_seeds",
    "finished_at",
    "result_json",
    "revision",
)


def _insert_run(
    con: sqlite3.Connection, run: Mapping[str, Any], result: Mapping[str, Any], run_id: int | None = None
) -> int:
    """Insert one live run (``run`` holds :data:`_RUN_COLUMNS`) with its epochs and finals; returns its id.

    The epochs and finals rows are derived from ``result`` here only, so a run
    committed by a worker and the same run imported from a copy have the same rows.
    ``run_id`` (a copied run's id) is kept when no run of this store has it; otherwise,
    and without it, the run takes the next id.
    """
    if run_id is not None and con.execute("SELECT 1 FROM runs WHERE run_id = ?", (run_id,)).fetchone() is not None:
        run_id = None
    cols = ("run_id", *_RUN_COLUMNS) if run_id is not None else _RUN_COLUMNS
    cur = con.execute(
        f"INSERT INTO runs ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
        [run_id, *[run[c] for c in _RUN_COLUMNS]] if run_id is not None else [run[c] for c in _RUN_COLUMNS],
    )
    run_id = int(cur.lastrowid or 0)
    for i, ep in enumerate(result.get("curve") or []):
        extra = {k: v for k, v in ep.items() if k not in EPOCH_COLUMNS and k != "epoch"}
        con.execute(
            f"INSERT INTO epochs VALUES (?, ?, {','.join('?' * len(EPOCH_COLUMNS))}, ?)",
            (
                run_id,
                int(ep.get("epoch", i)),
                *[_num(ep.get(c)) for c in EPOCH_COLUMNS],
                json.dumps(extra, sort_keys=True, default=_json_default),
            ),
        )
    con.execute(
        f"INSERT INTO finals VALUES (?, {','.join('?' * len(FINAL_COLUMNS))})",
        (run_id, *[_num(result.get(c)) for c in FINAL_COLUMNS]),
    )
    return run_id


def _canonical(obj: Any) -> str:
    """One spelling of a JSON value, for comparing a cell's content (NaN equal to NaN)."""
    return json.dumps(obj, sort_keys=True, default=_json_default)


def _same(field: str, here: Any, there: Any) -> bool:
    """Whether two cells' values of a content field agree in the precision an archive holds them."""
    return _canonical(comparable(field, here)) == _canonical(comparable(field, there))


def _num(value: Any) -> float | int | None:
    """A metric as a SQL number; None, NaN-free (JSON-invalid) values become NULL."""
    if value is None or isinstance(value, bool):
        return None if value is None else int(value)
    if isinstance(value, int):
        return value
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return None if f != f else f


def _json_default(obj: Any) -> Any:
    """numpy scalars and arrays in results serialise as plain JSON."""
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if hasattr(obj, "item"):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def open_existing(path: str | os.PathLike[str], *, check: bool = True) -> Store:
    """Open a store that must already exist (``status``, ``export``, ``leaderboard``).

    Raises ``StoreError`` (a ``UserError``) with the store's one-line reason (missing
    file, other schema version, damaged), so the commands need no conversion of their own.
    ``check=False`` skips the integrity check, to read what a damaged store still holds.
    """
    return Store(path, create=False, check=check, read_only=True)
