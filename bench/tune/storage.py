"""Where a study lives: an Optuna journal file (one machine) or an RDB URL (many machines).

- A path (the default ``results/tune.log``) opens ``optuna.storages.JournalStorage``
  over ``JournalFileBackend``: append-only and lock-protected, safe for several worker
  processes on one machine. A journal file may hold many studies.
- A URL (``postgresql://user@host:port/db``, ``mysql://...``) opens ``RDBStorage`` with
  Optuna's heartbeat: a trial whose worker stops beating for ``GRACE_S`` seconds is
  failed and re-queued with the same parameters (``RetryHeartbeatStaleTrialCallback``,
  the current name of ``RetryFailedTrialCallback``). This is the one for many machines,
  each running the same ``perdpp tune`` command.
- SQLite URLs work for one worker only: Optuna's FAQ warns that parallel writers
  hit "database is locked".

A journal is checked before a run appends to it (``repair=True``): a torn last record
(a write cut short by a crash or a full disk) is cut off with a one-line notice, since
Optuna would otherwise append right after it and every later read would fail; a damaged
record before the last one is refused with one line naming the file and the line.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import re
import signal
import sys
import threading
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import optuna

from perdpp.bench.tune.defaults import DEFAULT_STORAGE  # noqa: E402 - re-exported

HEARTBEAT_S = 30  # how often a running trial's worker proves it is alive (RDB only)
GRACE_S = 120  # silence after which that trial counts as dead and is retried
MAX_RETRY = 2  # retries of one trial's parameters before it is left failed

_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*://")


def kind(target: str) -> Literal["journal", "rdb"]:
    """``"rdb"`` for a URL, ``"journal"`` for a file path."""
    return "rdb" if _URL.match(target) else "journal"


def _rdb_url(url: str) -> str:
    """Pick an installed PostgreSQL driver when the URL names none.

    SQLAlchemy 2.1 maps a bare ``postgresql://`` to psycopg 3; psycopg2 is the common
    binary wheel, so fall back to it rather than fail on a missing module.
    """
    if url.startswith("postgres://"):
        url = "postgresql://" + url[len("postgres://") :]
    if url.startswith("postgresql://"):
        if importlib.util.find_spec("psycopg") is None:
            if importlib.util.find_spec("psycopg2") is None:
                raise ValueError("--storage: no PostgreSQL driver installed (pip install psycopg2-binary)")
            url = "postgresql+psycopg2://" + url[len("postgresql://") :]
    return url


@contextlib.contextmanager
def _journal_lock(path: str) -> Iterator[None]:
    """The lock ``JournalFileBackend`` takes around each append (its default, a symlink beside the file)."""
    lock = optuna.storages.journal.JournalFileSymlinkLock(path)
    lock.acquire()
    try:
        yield
    finally:
        lock.release()


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back in the main thread until the block ends.

    An interruption inside Optuna's append (between taking and releasing the journal's
    lock file, or half-way through a record) would leave the lock behind or turn into
    another error; deferred, it arrives as ``KeyboardInterrupt`` just after.
    """
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


class _JournalBackend(optuna.storages.journal.JournalFileBackend):
    """Optuna's journal file, each append uninterruptible by Ctrl-C or a worker's SIGTERM."""

    def append_logs(self, logs: list[dict]) -> None:
        with _signals_deferred():
            super().append_logs(logs)


def check_journal(path: str, repair: bool) -> None:
    """Refuse a journal with a damaged record; cut off a torn last record when ``repair``.

    Runs under Optuna's own journal lock, so a worker's append in progress is never
    taken for a torn record.
    """
    with _signals_deferred(), _journal_lock(path) if repair else contextlib.nullcontext():
        try:
            with open(path, "rb") as f:
                data = f.read()
        except OSError as exc:
            raise ValueError(f"--storage {path}: cannot read ({exc.strerror or exc})") from None
        end = data.rfind(b"\n") + 1
        for number, line in enumerate(data[:end].splitlines(), start=1):
            try:
                json.loads(line)
            except ValueError:
                raise ValueError(
                    f"--storage {path}: line {number} is a damaged record (not JSON); the "
                    f"trials recorded before it survive if the file is cut there"
                ) from None
        if end < len(data) and repair:
            try:
                os.truncate(path, end)
            except OSError as exc:
                raise ValueError(
                    f"--storage {path}: cannot cut off a torn last record ({exc.strerror or exc})"
                ) from None
            print(
                f"perdpp tune: {path}: cut off a torn last record ({len(data) - end} bytes of an interrupted write)",
                file=sys.stderr,
            )


def open_storage(target: str, workers: int = 1, repair: bool = False) -> optuna.storages.BaseStorage:
    """Open ``target`` (a journal path or an RDB URL); ``ValueError`` (one line) if it cannot be used.

    ``repair``: this process is about to append (``perdpp tune`` before its workers), so
    a journal's torn last record is cut off first (see the module docstring).
    """
    if kind(target) == "rdb":
        if target.startswith("sqlite") and workers > 1:
            raise ValueError(
                f"--storage {target}: SQLite is unsafe with several workers (use a journal file or PostgreSQL)"
            )
        url = _rdb_url(target)
        with warnings.catch_warnings():
            # The heartbeat arguments are marked experimental; they are the documented way.
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            try:
                return optuna.storages.RDBStorage(
                    url,
                    engine_kwargs={"pool_pre_ping": True} if not url.startswith("sqlite") else None,
                    heartbeat_interval=HEARTBEAT_S,
                    grace_period=GRACE_S,
                    heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(
                        max_retry=MAX_RETRY
                    ),
                )
            except Exception as exc:  # noqa: BLE001 - drivers raise their own types; the user needs one line
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise ValueError(f"--storage {_redact(target)}: cannot open ({first})") from None
    path = Path(target)
    if path.is_dir():
        raise ValueError(f"--storage {target}: is a folder (give a journal file path, e.g. {DEFAULT_STORAGE})")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        backend = _JournalBackend(str(path))
    except OSError as exc:
        raise ValueError(f"--storage {target}: cannot create ({exc.strerror or exc})") from None
    check_journal(str(path), repair)
    return optuna.storages.JournalStorage(backend)


def _redact(url: str) -> str:
    """The URL without its password, for messages."""
    return re.sub(r"://([^:/@]+):[^@/]*@", r"://\1:***@", url)
