"""The local executor: N worker processes on this machine sharing one store.

With one worker the loop runs inside the bench process (no start-up cost, and
a runner may be any callable). With more, each worker is a child process
(``python -m perdpp.bench.executors.child``) that claims and commits on its own, so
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

from perdpp.bench.executors.lifecycle import stop_children
from perdpp.bench.executors.monitor import Monitor
from perdpp.bench.executors.runner import GroupTask, Runner, runner_path
from perdpp.bench.executors.worker import WorkerReport, work
from perdpp.bench.progress import ProgressBar
from perdpp.bench.store import DEFAULT_LEASE_S, Provenance, Store, new_owner, new_session


def available_cpus() -> int:
    """The cores this process may run on (its affinity mask where the platform has one)."""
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
    session: str | None = None,
    claim_until: float | None = None,
) -> WorkerReport:
    """Run every task's unfinished cells with ``workers`` workers; returns a merged report.

    No worker claims a group after ``claim_until`` (a ``time.time()`` value; None: no limit).

    Every worker's owner id ends with ``session``, so the cells this run
    committed can be counted in the store afterwards.
    """
    keys = [k for t in tasks for k in t.cell_keys]
    bar = bar or ProgressBar(len(keys), enabled=False)
    session = session or new_session()
    if workers <= 1:
        with Monitor(store_path, keys, bar):
            return work(
                store_path, new_owner(session), tasks, runner, provenance, lease_s=lease_s, claim_until=claim_until
            )
    return _run_children(
        store_path, tasks, runner_path(runner), provenance, workers, lease_s, bar, keys, session, claim_until
    )


def _run_children(
    store_path: str,
    tasks: Sequence[GroupTask],
    runner: str,
    provenance: Provenance,
    workers: int,
    lease_s: float,
    bar: ProgressBar,
    keys: list[str],
    session: str,
    claim_until: float | None,
) -> WorkerReport:
    threads = max(1, available_cpus() // workers)
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    procs: list[subprocess.Popen[bytes]] = []
    with tempfile.TemporaryDirectory(prefix="perdpp-workers-") as tmp:
        for i in range(workers):
            # Every worker walks the same (longest-first) order; atomic claims
            # hand each group to the first worker that reaches it.
            spec = {
                "store": str(store_path),
                "session": session,
                "runner": runner,
                "lease_s": lease_s,
                "claim_until": claim_until,
                "threads": threads,
                "provenance": asdict(provenance),
                "tasks": [t.to_dict() for t in tasks],
                "index": i,
                "parent": os.getpid(),
            }
            path = Path(tmp) / f"worker{i}.json"
            path.write_text(json.dumps(spec))
            procs.append(subprocess.Popen([sys.executable, "-m", "perdpp.bench.executors.child", str(path)], env=env))
        try:
            with Monitor(store_path, keys, bar):
                codes = [p.wait() for p in procs]
        except BaseException:
            # Ctrl-C (the workers ignore the terminal's) or a fault here: stop them, so
            # that they hand their cells back and none outlives the command.
            stop_children(procs)
            raise
    report = WorkerReport()
    store = Store(store_path, create=False)
    try:
        report.committed = store.count_session_runs(session)
        all_done = all(s == "done" for s in store.cell_states(keys).values())
    finally:
        store.close()
    for i, code in enumerate(codes):
        if code < 0 and all_done:
            # Its cells were taken over by the others: nothing to resume.
            print(
                f"perdpp bench: worker {i} was killed by signal {-code}; the other workers finished its cells",
                file=sys.stderr,
            )
        elif code < 0:
            report.failures.append(f"worker {i} was killed by signal {-code}; rerun the same command to resume")
        elif code != 0:
            report.failures.append(f"worker {i} exited with code {code} (its error is printed above)")
    return report
