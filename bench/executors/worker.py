"""The worker loop: claim a group's free cells, train them in lockstep, commit each.

Every local worker (in the bench process or a child process) runs
:func:`work` over the same list of groups; atomic claims in the store decide
who runs what, so workers of two bench processes share a store safely. While a
group trains, a heartbeat thread renews its leases; if the worker dies the
leases lapse and any other worker takes the cells over.

A worker process runs it via ``python -m perdpp.bench.executors.child TASKFILE``.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field

from perdpp.bench.executors.runner import GroupTask, Runner, resolve
from perdpp.bench.store import DEFAULT_LEASE_S, Provenance, Store, StoreError

#: Test hook: after committing this many cells, SIGKILL the whole process group,
#: as ``kill -9`` of the bench would. Makes the resume test deterministic.
DIE_AFTER_ENV = "PERDPP_TEST_DIE_AFTER_CELLS"


@dataclass
class WorkerReport:
    """What one worker did."""

    committed: int = 0
    skipped: int = 0
    failures: list[str] = field(default_factory=list)


class Heartbeat:
    """Renews a set of leases every ``lease_s / 3`` seconds, on the worker's own store.

    :meth:`report` records the group's progress (0..1); the next renewal
    stores it, so a progress bar in any process sees how far the group is.
    A store fault (the file deleted, a full disk) stops the renewals and is
    kept in :attr:`error`; the worker raises it once the group returns.
    """

    def __init__(self, store: Store, owner: str, keys: Sequence[str], lease_s: float) -> None:
        self._store, self._owner, self._lease = store, owner, lease_s
        self._keys = list(keys)
        self._fraction: float | None = None
        self.error: StoreError | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="perdpp-heartbeat", daemon=True)

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def report(self, fraction: float) -> None:
        """The runner's progress callback (a float store: safe across threads)."""
        self._fraction = fraction

    def _run(self) -> None:
        # Renew often enough to keep the lease and to show progress every few seconds.
        period = min(self._lease / 3.0, 5.0)
        try:
            while not self._stop.wait(period):
                self._store.renew(self._owner, self._keys, self._lease, self._fraction)
        except StoreError as exc:
            self.error = exc


def _die_after(index: int) -> tuple[int, bool]:
    """The test hook: ``N`` (kill the process group after N commits) or ``N@I`` (kill only worker ``I``)."""
    raw = os.environ.get(DIE_AFTER_ENV, "").strip()
    count, _, who = raw.partition("@")
    if not count.isdigit() or (who and (not who.isdigit() or int(who) != index)):
        return 0, False
    return int(count), bool(who)


def _die(alone: bool) -> None:
    """Simulate ``kill -9`` of the bench (or, ``alone``, of this worker): no cleanup, no lease release."""
    sys.stderr.flush()
    try:
        if not alone:
            os.killpg(os.getpgrp(), signal.SIGKILL)
    finally:
        os.kill(os.getpid(), signal.SIGKILL)


def work(
    store_path: str,
    owner: str,
    tasks: Sequence[GroupTask],
    runner: Runner | str,
    provenance: Provenance,
    *,
    lease_s: float = DEFAULT_LEASE_S,
    poll_s: float = 1.0,
    index: int = 0,
    claim_until: float | None = None,
) -> WorkerReport:
    """Run every task's cells that nobody else has done, until all are done, or until ``claim_until``.

    Cells held by another live worker are waited for (and taken over if that
    worker's lease lapses), so when this returns without failures every cell
    of ``tasks`` is in the store. A runner exception releases the group's
    claims, is recorded, and the group is not retried by this worker. After
    ``claim_until`` (a ``time.time()`` value; None: no limit) it claims nothing more and
    returns once its running group is committed, leaving the rest for a later run.
    """
    run = resolve(runner)
    report = WorkerReport()
    die_after, alone = _die_after(index)
    store = Store(store_path, create=False)  # created by the bench command; never again here
    given_up: set[str] = set()
    try:
        while True:
            states = store.cell_states(k for t in tasks for k in t.cell_keys)
            open_tasks = [
                t
                for t in tasks
                if t.config_hash + repr(t.seeds) not in given_up and any(states.get(k) != "done" for k in t.cell_keys)
            ]
            if not open_tasks:
                return report
            progressed = False
            for task in open_tasks:
                if claim_until is not None and time.time() >= claim_until:
                    return report
                got = set(store.claim(owner, task.cell_keys, lease_s))
                if not got:
                    continue
                progressed = True
                sub = GroupTask(
                    task.config_hash,
                    task.config,
                    task.agent,
                    task.sampler,
                    [s for s, k in zip(task.seeds, task.cell_keys) if k in got],
                    [k for k in task.cell_keys if k in got],
                    task.eval_maps,
                )
                try:
                    with Heartbeat(store, owner, sub.cell_keys, lease_s) as beat:
                        results = run(sub, beat.report)
                    if beat.error is not None:
                        raise beat.error
                    if len(results) != len(sub.seeds):
                        raise RuntimeError(f"runner returned {len(results)} results for {len(sub.seeds)} seeds")
                except KeyboardInterrupt:
                    # Ctrl-C: hand the cells back at once instead of leaving them to the lease.
                    store.release(owner, sub.cell_keys, error="interrupted")
                    raise
                except StoreError:
                    raise  # the store itself failed: nothing to release into, no other group can commit
                except Exception:
                    err = traceback.format_exc()
                    store.release(owner, sub.cell_keys, error=err[-4000:])
                    given_up.add(task.config_hash + repr(task.seeds))
                    report.failures.append(
                        f"{sub.agent}+{sub.sampler} {sub.config.get('env.map')} "
                        f"seeds {sub.seeds}: {err.strip().splitlines()[-1]}"
                    )
                    print(err, file=sys.stderr)
                    continue
                for key, result in zip(sub.cell_keys, results):
                    if store.commit_result(owner, key, result, provenance, group_seeds=sub.seeds):
                        report.committed += 1
                        if die_after and report.committed >= die_after:
                            _die(alone)
                    else:
                        report.skipped += 1
            if not progressed:
                # Everything left is held by live workers elsewhere: wait for them.
                time.sleep(poll_s)
    finally:
        store.close()
