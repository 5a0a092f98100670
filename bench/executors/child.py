"""A local worker process: ``python -m perdpp.bench.executors.child TASKFILE``.

The task file is JSON written by :mod:`bench.executors.local`: ``store``,
``session`` (the bench run's tag; the owner id adds this process's pid), ``runner``,
``lease_s``, ``claim_until`` (a ``time.time()`` after which no group is claimed, or
null), ``threads``, ``provenance``, ``tasks`` (GroupTask dicts), ``index`` (this
worker's number) and ``parent`` (the bench's pid). The worker claims, runs and
commits on its own; exit code 0 when every cell it could reach is done, 1 when a group
failed, 2 on a store fault (one line), 130 when its parent stopped it. It dies with
its parent and leaves Ctrl-C to it (``bench.executors.lifecycle``).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from perdpp.bench.executors.lifecycle import INTERRUPTED, die_with_parent, stop_on_terminate
from perdpp.bench.executors.runner import GroupTask
from perdpp.bench.executors.worker import work
from perdpp.bench.store import Provenance, StoreError, new_owner


def _limit_threads(threads: int) -> None:
    """Pin torch's intra-op threads so N workers do not oversubscribe the cores."""
    if threads <= 0:
        return
    try:
        import torch
    except ImportError:
        return
    torch.set_num_threads(threads)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the worker described by the task file named in ``argv``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 1:
        print("usage: python -m perdpp.bench.executors.child TASKFILE", file=sys.stderr)
        return 2
    spec: dict[str, Any] = json.loads(Path(args[0]).read_text())
    if "parent" in spec:
        die_with_parent(int(spec["parent"]))
    stop_on_terminate()
    _limit_threads(int(spec.get("threads", 0)))
    try:
        report = work(
            spec["store"],
            new_owner(spec["session"]),
            [GroupTask.from_dict(t) for t in spec["tasks"]],
            spec["runner"],
            Provenance(**spec["provenance"]),
            lease_s=float(spec["lease_s"]),
            index=int(spec.get("index", 0)),
            claim_until=spec.get("claim_until"),
        )
    except KeyboardInterrupt:
        return INTERRUPTED  # its claims are released; the bench prints the one line
    except StoreError as exc:
        print(f"perdpp worker {spec.get('index', 0)}: {exc}", file=sys.stderr)
        return 2
    for f in report.failures:
        print(f"perdpp worker: failed: {f}", file=sys.stderr)
    return 1 if report.failures else 0


if __name__ == "__main__":
    sys.exit(main())
