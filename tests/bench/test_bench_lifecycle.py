"""Worker processes live and die with their command: no orphans, one killed worker, Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from perdpp.bench.liveness import process_gone

REPO = Path(__file__).resolve().parents[2]
TINY = [
    "--set",
    "train.epochs=2",
    "--set",
    "train.epoch_steps=100",
    "--set",
    "train.final_window=1",
    "--set",
    "agent.learning_starts=50",
    "--set",
    "env.max_episode_steps=50",
]

PARENT = """
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", sys.argv[1], sys.argv[2]])
print(child.pid, flush=True)
time.sleep(60)
"""
CHILD = """
import os, sys, time
from perdpp.bench.executors.lifecycle import die_with_parent
die_with_parent(os.getppid())
open(sys.argv[1], "w").close()
time.sleep(60)
"""


def _gone(pid: int, within: float = 10.0) -> bool:
    end = time.monotonic() + within
    while time.monotonic() < end:
        if process_gone(os.uname().nodename, pid):
            return True
        time.sleep(0.1)
    return False


#: ``python -m perdpp.bench ARGS`` with Ctrl-C at its default: a process started in the background by a
#: non-interactive shell (``nohup make test &``, many CI runners) inherits SIGINT ignored, and Python keeps it
#: ignored, so the Ctrl-C these tests send would reach nothing.
PERDPP = [
    sys.executable,
    "-c",
    "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
    "os.execv(sys.executable, [sys.executable, '-m', 'perdpp.bench', *sys.argv[1:]])",
]


def _communicate(proc: subprocess.Popen, timeout: float) -> tuple[str, str]:
    """``proc.communicate(timeout)``; past the timeout, every process of its group prints its Python stacks
    (SIGUSR1) and is killed, and the test fails with what they printed."""
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        pass
    os.killpg(proc.pid, signal.SIGUSR1)
    time.sleep(2.0)
    os.killpg(proc.pid, signal.SIGKILL)
    out, err = proc.communicate()
    pytest.fail(f"still running {timeout:.0f} s after Ctrl-C; the stacks of its processes:\n{err}")


def _wait_for(what, within: float = 120.0) -> None:  # noqa: ANN001
    end = time.monotonic() + within
    while time.monotonic() < end:
        if what():
            return
        time.sleep(0.2)
    raise AssertionError("timed out")


def test_a_worker_dies_with_its_parent(tmp_path: Path) -> None:
    ready = tmp_path / "ready"
    parent = subprocess.Popen([sys.executable, "-c", PARENT, CHILD, str(ready)], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    _wait_for(ready.exists, 30)
    parent.kill()  # SIGKILL: no chance to clean up
    parent.wait()
    assert _gone(child), "the worker outlived its parent"


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(x) for x in path.read_text().split()] if path.exists() else []


def _running(store: Path) -> int:
    import sqlite3

    if not store.exists():
        return 0
    try:
        con = sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=5)
        n = con.execute("SELECT COUNT(*) FROM cells WHERE state = 'running'").fetchone()[0]
        con.close()
        return int(n)
    except sqlite3.Error:
        return 0


LONG = [
    "--set",
    "train.epochs=400",
    "--set",
    "train.epoch_steps=100",
    "--set",
    "train.final_window=1",
    "--set",
    "agent.learning_starts=50",
    "--set",
    "env.max_episode_steps=50",
]


def _bench(store: Path, *extra: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [
            *PERDPP,
            "bench",
            "--runs",
            "dqn",
            "--maps",
            "map1",
            "--seeds",
            "0-3",
            "--group-size",
            "1",
            "--workers",
            "2",
            "--quiet",
            "--store",
            str(store),
            *extra,
        ],
        cwd=REPO,
        env=dict(os.environ, **(env or {})),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


@pytest.mark.slow
def test_killing_the_bench_alone_kills_its_workers(tmp_path: Path) -> None:
    store = tmp_path / "s.db"
    proc = _bench(store, *LONG)
    _wait_for(lambda: _running(store) >= 2)
    workers = _children(proc.pid)
    assert len(workers) == 2
    proc.kill()  # the bench only, not its process group
    proc.communicate()
    assert all(_gone(w) for w in workers), "workers kept training after their bench was killed"


@pytest.mark.slow
def test_one_worker_killed_the_other_finishes_exit_0(tmp_path: Path) -> None:
    store = tmp_path / "s.db"
    proc = _bench(store, *TINY, env={"PERDPP_TEST_DIE_AFTER_CELLS": "1@1"})
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert "worker 1 was killed by signal 9; the other workers finished its cells" in err
    assert "rerun" not in err
    status = subprocess.run(
        [sys.executable, "-m", "perdpp.bench", "status", "--store", str(store), "--json"],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert json.loads(status.stdout)["experiments"][0]["done"] == 4


@pytest.mark.slow
def test_ctrl_c_of_bench_with_workers_prints_one_line(tmp_path: Path) -> None:
    store = tmp_path / "s.db"
    proc = _bench(store, *LONG)
    _wait_for(lambda: _running(store) >= 2)
    workers = _children(proc.pid)
    os.killpg(proc.pid, signal.SIGINT)  # as the terminal sends it: to every process of the group
    out, err = _communicate(proc, 60)
    assert proc.returncode == 130
    assert err.strip().splitlines() == ["perdpp: interrupted"], err
    assert all(_gone(w) for w in workers)
    assert _running(store) == 0  # the workers handed their cells back


def test_ctrl_c_of_tune_with_workers_prints_one_line(tmp_path: Path) -> None:
    storage = tmp_path / "t.log"
    here = REPO / "tests" / "tune"
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(here), os.environ.get("PYTHONPATH", "")]),
        PERDPP_TEST_SYNTH_SLEEP="0.5",
    )
    proc = subprocess.Popen(
        [
            *PERDPP,
            "tune",
            "--trainer",
            "tune_synthetic:Trainer",
            "--storage",
            str(storage),
            "--study",
            "int",
            "--quiet",
            "--workers",
            "2",
            "--trials",
            "20",
            "--maps",
            "map1",
            "--epochs",
            "20",
            "--seeds",
            "0",
        ],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )

    def trials_running() -> bool:
        return storage.exists() and storage.read_text().count('"worker"') >= 2

    _wait_for(trials_running, 60)
    workers = _children(proc.pid)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = _communicate(proc, 60)
    assert proc.returncode == 130
    assert err.strip().splitlines() == ["perdpp: interrupted"], err
    assert all(_gone(w) for w in workers)
