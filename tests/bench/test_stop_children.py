"""``stop_children`` ends every worker in bounded time, and SIGUSR1 shows a worker's stacks."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

from perdpp.bench.executors.lifecycle import stop_children

# A worker as the executors start one: stop_on_terminate, then a loop. With "swallow N" its
# SIGTERM handler drops the first N signals (as one raised inside a C callback is dropped).
WORKER = """
import signal, sys, time
from perdpp.bench.executors import lifecycle
lifecycle.stop_on_terminate()
left = int(sys.argv[1])
if left:
    def drop(signum, frame):
        global left
        left -= 1
        if left < 0:
            raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, drop)
open(sys.argv[2], "w").close()
try:
    while True:
        time.sleep(0.01)
except KeyboardInterrupt:
    sys.exit(130)
"""


def _start(tmp_path: Path, swallow: int, name: str) -> subprocess.Popen:
    ready = tmp_path / name
    proc = subprocess.Popen([sys.executable, "-c", WORKER, str(swallow), str(ready)], stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 60
    while not ready.exists():
        assert time.monotonic() < end, "worker did not start"
        time.sleep(0.05)
    return proc


def test_a_worker_that_obeys_stops_at_the_first_sigterm(tmp_path: Path) -> None:
    proc = _start(tmp_path, 0, "a")
    stop_children([proc], resend_s=30.0, kill_s=60.0)
    assert proc.returncode == 130


def test_a_lost_sigterm_is_sent_again(tmp_path: Path) -> None:
    proc = _start(tmp_path, 1, "b")
    t0 = time.monotonic()
    stop_children([proc], resend_s=0.5, kill_s=60.0)
    assert proc.returncode == 130  # the second SIGTERM stopped it, not SIGKILL
    assert time.monotonic() - t0 < 30.0


def test_a_worker_deaf_to_sigterm_is_killed(tmp_path: Path) -> None:
    deaf, fine = _start(tmp_path, 10**6, "c"), _start(tmp_path, 0, "d")
    stop_children([deaf, fine], resend_s=0.3, kill_s=1.0)
    assert deaf.returncode == -signal.SIGKILL
    assert fine.returncode == 130


def test_sigusr1_prints_a_workers_stack_and_it_goes_on(tmp_path: Path) -> None:
    proc = _start(tmp_path, 0, "e")
    proc.send_signal(signal.SIGUSR1)
    time.sleep(0.5)
    assert proc.poll() is None
    stop_children([proc])
    err = proc.stderr.read() if proc.stderr else ""
    assert "most recent call first" in err and "<string>" in err, err
