"""Running an expanded experiment against a store: register, resume, execute.

This is what ``perdpp bench`` does once the grid is valid: record the
experiment and its cells, optionally supersede earlier results (``--fresh``),
turn the groups that still have unfinished cells into tasks, and hand them to
an executor. Finished cells are skipped, so rerunning a command resumes it.
A cell's store key carries this code's results revision (:func:`store.cell_key`),
so a cell finished at an older revision is run again (its old run is kept).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any

from perdpp.bench import executors
from perdpp.bench.executors.provenance import collect
from perdpp.bench.executors.runner import DEFAULT_RUNNER, GroupTask, Runner
from perdpp.bench.grid import Experiment
from perdpp.bench.progress import ProgressBar
from perdpp.bench.store import DEFAULT_LEASE_S, CellRecord, Provenance, Store, new_session


@dataclass
class BenchOutcome:
    """What a bench run did, for the command's summary line and for tests."""

    experiment: str
    total: int
    done_before: int
    done_after: int
    committed: int
    failures: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failures and self.done_after == self.total


def register(store: Store, exp: Experiment) -> None:
    """Record ``exp`` and its cells in the store (existing cells keep their state); one line when the grid is
    narrower than the one registered under its name before (``--maps`` on a preset, say), whose page then
    shows the narrower grid."""
    records = [
        CellRecord(c.key, c.config_hash, c.seed, c.agent, c.sampler, c.map, c.config, c.label, c.variant)
        for c in exp.cells
    ]
    spec = exp.spec
    dropped = store.register_experiment(
        spec.name,
        records,
        source=spec.source,
        description=spec.description,
        protocol=spec.protocol,
        spec=spec.to_dict(),
    )
    if dropped:
        print(
            f"perdpp bench: experiment {spec.name} now holds this grid's {len(records)} cells; {dropped} done "
            "cell(s) it held before are left out of it (and of its page and --experiment exports), though kept in "
            "the store: run the whole grid (or --experiment another name) to have them back",
            file=sys.stderr,
        )


#: Rough per-env-step cost relative to one-step DQN, measured on 2 cores with
#: 10 lockstep seeds (HDBSCAN dominates elastic; the DPP stage adds to per_dpp).
_AGENT_COST = {"elastic": 4.0}
_SAMPLER_COST = {"per_dpp": 2.2, "dpp": 2.0, "per": 1.2}


def estimated_cost(task: GroupTask) -> float:
    """Relative cost of a task, for longest-first scheduling (units: DQN seed-steps)."""
    c = task.config
    steps = float(c.get("train.epochs", 1)) * float(c.get("train.epoch_steps", 1)) * len(task.seeds)
    return steps * _AGENT_COST.get(str(c.get("agent.name")), 1.0) * _SAMPLER_COST.get(str(c.get("sampler.name")), 1.0)


def tasks_for(exp: Experiment, states: dict[str, str]) -> list[GroupTask]:
    """One task per group that still has unfinished cells (only those cells).

    Longest first: workers take tasks in this order, so the expensive groups
    (PDED, Elastic) start at once and the cheap ones fill in at the end, which
    shortens the whole run (LPT scheduling).
    """
    tasks = []
    for g in exp.groups():
        todo = [c for c in g.cells if states.get(c.key) != "done"]
        if not todo:
            continue
        first = g.first
        tasks.append(
            GroupTask(
                g.config_hash,
                first.config,
                first.agent,
                first.sampler,
                [c.seed for c in todo],
                [c.key for c in todo],
                list(first.eval_maps),
            )
        )
    return sorted(tasks, key=estimated_cost, reverse=True)  # stable: grid order among equals


def _map_digests(exp: Experiment) -> dict[str, str]:
    """Cell key -> digest of the task (map, and placed agents) the cell names, as read when the grid was planned."""
    return {c.key: c.task_digest for c in exp.cells}


def run_experiment(
    exp: Experiment,
    store_path: str,
    *,
    executor: str = "local",
    workers: int = 1,
    runner: Runner | str = DEFAULT_RUNNER,
    fresh: bool = False,
    address: str | None = None,
    lease_s: float = DEFAULT_LEASE_S,
    progress: bool = False,
    provenance: Provenance | None = None,
    ray_init: dict[str, Any] | None = None,
    claim_until: float | None = None,
) -> BenchOutcome:
    """Run every unfinished cell of ``exp`` into the store at ``store_path`` (claiming none after
    ``claim_until``, a ``time.time()`` value, when given)."""
    keys = [c.key for c in exp.cells]
    store = Store(store_path)
    try:
        register(store, exp)
        if fresh:
            store.reset_cells(keys)
        else:
            stale = store.stale_cells(_map_digests(exp))
            if stale:
                print(
                    f"perdpp bench: {len(stale)} finished cell(s) were trained on an older version of their "
                    "map file; running them again",
                    file=sys.stderr,
                )
                store.reset_cells(stale)
        states = store.cell_states(keys)
    finally:
        store.close()
    done_before = sum(1 for s in states.values() if s == "done")
    tasks = tasks_for(exp, states)
    report = executors.WorkerReport()
    session = new_session()
    if tasks:
        bar = ProgressBar(len(keys), done_before, enabled=progress)
        report = executors.run(
            executor,
            store_path,
            tasks,
            provenance=provenance or collect(),
            runner=runner,
            workers=workers,
            address=address,
            lease_s=lease_s,
            bar=bar,
            ray_init=ray_init,
            session=session,
            claim_until=claim_until,
        )
    store = Store(store_path, create=False)
    try:
        done_after = sum(1 for s in store.cell_states(keys).values() if s == "done")
        committed = store.count_session_runs(session)
    finally:
        store.close()
    return BenchOutcome(exp.name, len(keys), done_before, done_after, committed, report.failures)
