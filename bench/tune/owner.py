"""Who runs a trial, and whether that worker is still alive.

Optuna's heartbeat works only with RDB storages. With the journal file (one machine),
each trial records its worker as the user attribute ``worker`` =
``{"host", "pid", "start"}``; a later run fails and retries the RUNNING trials whose
worker is gone. ``start`` is the process start time in clock ticks since boot (Linux
``/proc/<pid>/stat``), so a pid the kernel has since given to another process does
not pass for the old worker.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping


def _start_ticks(pid: int) -> int | None:
    """Start time of ``pid`` in clock ticks since boot, or None where /proc is absent or the pid is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read()
    except OSError:
        return None
    # The command name (field 2) may hold spaces and parentheses: split after the last ')'.
    fields = stat[stat.rindex(b")") + 2:].split()
    return int(fields[19])  # field 22 of stat(5); fields[0] is field 3


def _state(pid: int) -> str | None:
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read()
    except OSError:
        return None
    return stat[stat.rindex(b")") + 2:].split()[0].decode()


def worker_identity() -> dict[str, object]:
    """This process as a trial's owner: ``{"host": ..., "pid": ..., "start": ...}``."""
    pid = os.getpid()
    return {"host": socket.gethostname(), "pid": pid, "start": _start_ticks(pid)}


def worker_gone(owner: Mapping[str, object]) -> bool:
    """True only when ``owner`` ran on this host and that process no longer exists.

    A worker on another host cannot be checked from here, so it counts as alive (the
    journal file is meant for one machine; use an RDB storage, with its heartbeat, for
    many). A zombie (killed, not yet reaped) counts as gone.
    """
    if owner.get("host") != socket.gethostname():
        return False
    try:
        pid = int(owner["pid"])  # type: ignore[arg-type]
    except (KeyError, TypeError, ValueError):
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        pass  # exists, owned by another user
    if _state(pid) == "Z":
        return True
    start = owner.get("start")
    now = _start_ticks(pid)
    return start is not None and now is not None and int(start) != now  # type: ignore[arg-type]
