"""A worker process's ties to the command that started it.

- ``die_with_parent``: the kernel kills the worker when its parent dies, so killing
  ``perdpp bench`` or ``perdpp tune`` (even with ``kill -9``) leaves no orphan training on.
- ``stop_on_terminate``: the worker ignores the terminal's Ctrl-C (the parent decides,
  and prints the command's one line) and turns the parent's SIGTERM into
  ``KeyboardInterrupt``, so it hands its work back and exits quietly. SIGUSR1 prints
  every thread's Python stack on stderr (``kill -USR1 PID`` on a worker that seems stuck).
- ``stop_children``: the parent's side of a stop, bounded in time: SIGTERM, SIGTERM
  again after :data:`RESEND_S` to a worker that is still running (the first one can be
  lost: an exception raised inside a C callback, such as llvmlite's while numba compiles,
  is printed and dropped), SIGKILL after :data:`KILL_S`. A killed worker's unfinished
  work is what a crash leaves, and a rerun takes it up (an expired lease, a trial whose
  worker is gone).
"""

from __future__ import annotations

import ctypes
import faulthandler
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence

INTERRUPTED = 130  # a worker's exit code after SIGTERM from its parent (128 + SIGINT, as a shell reports Ctrl-C)
RESEND_S = 10.0  # a worker still running this long after SIGTERM gets it again
KILL_S = 30.0  # and this long after it, SIGKILL


def die_with_parent(parent: int) -> None:
    """Linux: have the kernel SIGKILL this process when ``parent`` dies (elsewhere: nothing)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before prctl took effect
        os.kill(os.getpid(), signal.SIGKILL)


def stop_on_terminate(before: Callable[[], None] | None = None) -> None:
    """Ignore SIGINT; raise ``KeyboardInterrupt`` on SIGTERM (after ``before()``, e.g. to quiet a logger)."""

    def handler(signum: int, frame: object) -> None:
        if before is not None:
            before()
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, handler)
    stacks_on_usr1()


def stacks_on_usr1() -> None:
    """SIGUSR1 prints every thread's Python stack on the process's stderr (where there is SIGUSR1 and a
    real stderr: nothing under a caller that replaced ``sys.__stderr__``)."""
    if not hasattr(signal, "SIGUSR1") or sys.__stderr__ is None:
        return
    try:
        faulthandler.register(signal.SIGUSR1, file=sys.__stderr__, all_threads=True)
    except (OSError, ValueError, RuntimeError):
        return


def stop_children(procs: Sequence[subprocess.Popen], resend_s: float = RESEND_S, kill_s: float = KILL_S) -> None:
    """SIGTERM every worker still running and wait for all of them: SIGTERM again to those left
    after ``resend_s``, SIGKILL to those left after ``kill_s`` (see the module docstring)."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    start = time.monotonic()
    resent = False
    while any(p.poll() is None for p in procs):
        waited = time.monotonic() - start
        if waited >= kill_s:
            for p in procs:
                if p.poll() is None:
                    p.kill()
            break
        if waited >= resend_s and not resent:
            resent = True
            for p in procs:
                if p.poll() is None:
                    p.terminate()
        time.sleep(0.05)
    for p in procs:
        p.wait()
