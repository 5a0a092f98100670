"""The local executor: N worker processes on this machine sharing one store.

With one worker the loop runs inside the bench process (no start-up cost, and
a runner may be any callable). With more, each worker is a child process
(``python -m bench.executors.worker``) that claims and commits on its own, so
the bench process only draws progress; torch threads are split between them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from bench.executors.monitor import Monitor
from bench.executors.runner import GroupTask, Runner, runner_path
from bench.executors.worker import WorkerReport, work
from bench.progress import ProgressBar
from bench.store import DEFAULT_LEASE_S, Provenance, Store, new_owner


def _cpus() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def run_local(
    store_path: str,
    tasks: Sequence[GroupTask],
    *,
    runner: Runner | str,
    provenance: Provenance,
    workers: int = 1,
    lease_s: float = DEFAULT_LEASE_S,
    bar: ProgressBar | None = None,
) -> WorkerReport:
    """Run every task's unfinished cells with ``workers`` workers; returns a merged report."""
    keys = [k for t in tasks for k in t.cell_keys]
    bar = bar or ProgressBar(len(keys), enabled=False)
    if workers <= 1:
        with Monitor(store_path, keys, bar):
            return work(store_path, new_owner(), tasks, runner, provenance, lease_s=lease_s)
    return _run_children(store_path, tasks, runner_path(runner), provenance, workers, lease_s, bar, keys)


def _run_children(
    store_path: str,
    tasks: Sequence[GroupTask],
    runner: str,
    provenance: Provenance,
    workers: int,
    lease_s: float,
    bar: ProgressBar,
    keys: list[str],
) -> WorkerReport:
    threads = max(1, _cpus() // workers)
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    procs: list[subprocess.Popen[bytes]] = []
    with tempfile.TemporaryDirectory(prefix="perdpp-workers-") as tmp:
        for i in range(workers):
            # Each worker starts at a different group so they do not all queue
            # on the first one's claim.
            shift = (i * len(tasks)) // workers
            order = list(tasks[shift:]) + list(tasks[:shift])
            spec = {
                "store": str(store_path),
                "owner": "",
                "runner": runner,
                "lease_s": lease_s,
                "threads": threads,
                "provenance": asdict(provenance),
                "tasks": [t.to_dict() for t in order],
            }
            path = Path(tmp) / f"worker{i}.json"
            path.write_text(json.dumps(spec))
            procs.append(subprocess.Popen([sys.executable, "-m", "bench.executors.worker", str(path)], env=env))
        try:
            with Monitor(store_path, keys, bar):
                codes = [p.wait() for p in procs]
        except BaseException:
            for p in procs:
                p.terminate()
            for p in procs:
                p.wait()
            raise
    report = WorkerReport()
    for i, code in enumerate(codes):
        if code < 0:
            report.failures.append(f"worker {i} was killed by signal {-code}; rerun the same command to resume")
        elif code != 0:
            report.failures.append(f"worker {i} exited with code {code} (its error is printed above)")
    store = Store(store_path)
    try:
        states = store.cell_states(keys)
    finally:
        store.close()
    report.committed = sum(1 for s in states.values() if s == "done")
    return report
