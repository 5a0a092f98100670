"""Executors: where a benchmark's cells run.

- ``local`` (default): worker processes on this machine (``--workers N``),
  each claiming cells from the store and committing its own results.
- ``ray``: a Ray cluster (``--executor ray [--address ...]``); the driver
  claims cells, ships them to the cluster and writes the results itself.

Both run the same injectable runner (:mod:`bench.executors.runner`) over the
same :class:`~bench.executors.runner.GroupTask` list and return a
:class:`~bench.executors.worker.WorkerReport`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from perdpp.bench.executors.runner import DEFAULT_RUNNER, GroupTask, Runner
from perdpp.bench.executors.worker import WorkerReport
from perdpp.bench.progress import ProgressBar
from perdpp.bench.store import DEFAULT_LEASE_S, Provenance

EXECUTORS = ("local", "ray")


def run(
    executor: str,
    store_path: str,
    tasks: Sequence[GroupTask],
    *,
    provenance: Provenance,
    runner: Runner | str = DEFAULT_RUNNER,
    workers: int = 1,
    address: str | None = None,
    lease_s: float = DEFAULT_LEASE_S,
    bar: ProgressBar | None = None,
    ray_init: dict[str, Any] | None = None,
    session: str | None = None,
    claim_until: float | None = None,
) -> WorkerReport:
    """Run ``tasks`` with the named executor; unknown names list the valid ones.

    ``claim_until`` (a ``time.time()`` value): no group is claimed after it; groups already
    running finish and are committed, the rest stay for a later run.
    """
    if executor == "local":
        from perdpp.bench.executors.local import run_local

        return run_local(
            store_path,
            tasks,
            runner=runner,
            provenance=provenance,
            workers=workers,
            lease_s=lease_s,
            bar=bar,
            session=session,
            claim_until=claim_until,
        )
    if executor == "ray":
        from perdpp.bench.executors.ray_driver import run_ray

        return run_ray(
            store_path,
            tasks,
            runner=runner,
            provenance=provenance,
            address=address,
            lease_s=lease_s,
            bar=bar,
            init_kwargs=ray_init,
            session=session,
            claim_until=claim_until,
        )
    raise ValueError(f"unknown executor {executor!r} (valid: {', '.join(EXECUTORS)})")


__all__ = ["DEFAULT_RUNNER", "EXECUTORS", "GroupTask", "Runner", "WorkerReport", "run"]
