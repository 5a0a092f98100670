"""The Ray executor: the driver claims cells, ships groups to a cluster, writes results.

Workers need nothing but this package installed: no shared filesystem and no
store access. The driver holds every claim under its own owner id and renews
the leases of groups in flight, so a second bench process (local or Ray) on
the same store cooperates exactly as local workers do. Each task runs a group
in lockstep on one cluster CPU and returns its results with the machine and
package versions it ran with, which the driver records.

Paper maps and generated family members are built into the package; a map
given as a file path must exist at that path on the workers too.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from perdpp.bench.executors.monitor import Monitor
from perdpp.bench.executors.provenance import machine_info, package_versions
from perdpp.bench.executors.runner import GroupTask, Runner, resolve, runner_path
from perdpp.bench.executors.worker import Heartbeat, WorkerReport
from perdpp.bench.progress import ProgressBar
from perdpp.bench.store import DEFAULT_LEASE_S, Provenance, Store, new_owner


def _remote_run(runner: str, task: dict[str, Any]) -> tuple[list[dict[str, Any]], dict[str, Any], dict[str, str]]:
    """Body of the Ray task: run one group, report where it ran."""
    import torch

    torch.set_num_threads(1)  # one cluster CPU per task, as requested from Ray
    # Progress stays on the worker: reporting it would need a channel back to
    # the driver per task, for a finer ETA only.
    results = resolve(runner)(GroupTask.from_dict(task), lambda fraction: None)
    return results, machine_info(), package_versions()


class _HeldLeases:
    """The driver's live claims: one heartbeat renewing all groups in flight."""

    def __init__(self, store: Store, owner: str, lease_s: float) -> None:
        self._args = (store, owner, lease_s)
        self._hb: Heartbeat | None = None
        self._keys: list[str] = []

    def set(self, keys: list[str]) -> None:
        if keys == self._keys:
            return
        if self._hb is not None:
            self._hb.__exit__(None, None, None)
            self._hb = None
        self._keys = keys
        if keys:
            store, owner, lease = self._args
            self._hb = Heartbeat(store, owner, keys, lease).__enter__()

    def close(self) -> None:
        self.set([])


def run_ray(
    store_path: str,
    tasks: Sequence[GroupTask],
    *,
    runner: Runner | str,
    provenance: Provenance,
    address: str | None = None,
    lease_s: float = DEFAULT_LEASE_S,
    bar: ProgressBar | None = None,
    init_kwargs: dict[str, Any] | None = None,
    session: str | None = None,
    claim_until: float | None = None,
) -> WorkerReport:
    """Run every task's unfinished cells on a Ray cluster (``address=None``: start a local one).

    No group is claimed after ``claim_until`` (a ``time.time()`` value; None: no limit); the
    groups in flight then finish and the driver returns."""
    import ray

    if not ray.is_initialized():
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=True, **(init_kwargs or {}))
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = f" at {address}" if address else ""
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ConnectionError(f"cannot start or reach Ray{where}: {first}") from exc
    remote = ray.remote(num_cpus=1, max_retries=0)(_remote_run)
    slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
    name = runner_path(runner)
    owner = new_owner(session)
    keys = [k for t in tasks for k in t.cell_keys]
    bar = bar or ProgressBar(len(keys), enabled=False)
    report = WorkerReport()
    store = Store(store_path, create=False)
    leases = _HeldLeases(store, owner, lease_s)
    inflight: dict[Any, GroupTask] = {}
    given_up: set[int] = set()
    try:
        with Monitor(store_path, keys, bar):
            while True:
                states = store.cell_states(keys)
                busy = {k for t in inflight.values() for k in t.cell_keys}
                pending = [
                    i
                    for i, t in enumerate(tasks)
                    if i not in given_up and any(states.get(k) != "done" and k not in busy for k in t.cell_keys)
                ]
                closed = claim_until is not None and time.time() >= claim_until
                for i in [] if closed else pending:
                    if len(inflight) >= slots:
                        break
                    t = tasks[i]
                    got = set(store.claim(owner, [k for k in t.cell_keys if k not in busy], lease_s))
                    if not got:
                        continue
                    sub = replace(
                        t,
                        seeds=[s for s, k in zip(t.seeds, t.cell_keys) if k in got],
                        cell_keys=[k for k in t.cell_keys if k in got],
                    )
                    inflight[remote.remote(name, sub.to_dict())] = sub
                    busy |= got
                leases.set(sorted(busy))
                if not inflight:
                    if closed:
                        return report
                    if not any(
                        states.get(k) != "done" for i, t in enumerate(tasks) if i not in given_up for k in t.cell_keys
                    ):
                        return report
                    time.sleep(1.0)  # the rest is held by another live bench: wait for it
                    continue
                ready, _ = ray.wait(list(inflight), num_returns=1, timeout=1.0)
                for ref in ready:
                    sub = inflight.pop(ref)
                    try:
                        results, machine, versions = ray.get(ref)
                    except Exception as exc:  # a task error: release its cells, keep going
                        store.release(owner, sub.cell_keys, error=str(exc)[-4000:])
                        given_up.add(next(i for i, t in enumerate(tasks) if sub.cell_keys[0] in t.cell_keys))
                        report.failures.append(
                            f"{sub.agent}+{sub.sampler} {sub.config.get('env.map')} "
                            f"seeds {sub.seeds}: {str(exc).strip().splitlines()[-1]}"
                        )
                        continue
                    prov = replace(provenance, packages=versions, machine=machine)
                    for key, result in zip(sub.cell_keys, results):
                        if store.commit_result(owner, key, result, prov, group_seeds=sub.seeds):
                            report.committed += 1
                        else:
                            report.skipped += 1
    finally:
        leases.close()
        for ref in inflight:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # already finished or the cluster is gone: nothing to stop
                pass
        if inflight:
            store.release(owner, [k for t in inflight.values() for k in t.cell_keys], error="driver stopped")
        store.close()
