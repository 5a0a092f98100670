"""Whether a process that claimed work (a bench cell, a tuning trial) is still alive.

Claims record the claimant's host and pid (and, where known, its start time in
clock ticks since boot from Linux ``/proc/<pid>/stat``, so that a pid the kernel
has since given to another process does not pass for the old one). Only a
process on this host can be checked; anything else counts as alive, and its
claim is left to its lease or heartbeat.
"""

from __future__ import annotations

import os
import socket


def _stat_fields(pid: int) -> list[bytes] | None:
    """Fields 3.. of ``/proc/<pid>/stat`` (after the command name), or None where unreadable."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read()
    except OSError:
        return None
    # The command name (field 2) may hold spaces and parentheses: split after the last ')'.
    return stat[stat.rindex(b")") + 2 :].split()


def start_ticks(pid: int) -> int | None:
    """Start time of ``pid`` in clock ticks since boot, or None where /proc is absent or the pid is gone."""
    fields = _stat_fields(pid)
    return None if fields is None else int(fields[19])  # field 22 of stat(5)


def process_gone(host: str, pid: int, start: int | None = None) -> bool:
    """True only when ``pid`` ran on this host and that process no longer exists.

    A zombie (killed, not yet reaped by its parent) counts as gone; so does a pid
    now held by a process that started at another time than ``start`` (when given).
    Errs towards "alive": a wrong "alive" only means waiting for a lease.
    """
    if host != socket.gethostname():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        pass  # exists, owned by another user
    fields = _stat_fields(pid)
    if fields is not None and fields[0] == b"Z":
        return True
    now = None if fields is None else int(fields[19])
    return start is not None and now is not None and int(start) != now
