"""Running one group of cells: the seam between the benchmark and the agents.

A *runner* takes a :class:`GroupTask` (one configuration and the seeds to
train in lockstep) and a progress callback (the share of the group's training
done, 0..1; it may never call it) and returns one result dict per seed, in
seed order. The
default, :func:`train_group`, builds the configuration and calls
``agents.train``; tests and other backends pass their own. Runners are named by
``"module:function"`` so a worker process or a Ray task can import them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from perdpp.bench.refs import resolve_ref

if TYPE_CHECKING:
    from perdpp.agents.config import ExperimentConfig
    from perdpp.agents.loop import TrainedGroup

Progress = Callable[[float], None]
Runner = Callable[["GroupTask", Progress], list[dict[str, Any]]]
DEFAULT_RUNNER = "perdpp.bench.executors.runner:train_group"


@dataclass(frozen=True)
class GroupTask:
    """One configuration and the seeds of it to train together."""

    config_hash: str
    config: dict[str, Any]
    agent: str
    sampler: str
    seeds: list[int]
    cell_keys: list[str]
    eval_maps: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GroupTask:
        return cls(**d)


def runner_path(runner: Runner | str) -> str:
    """The ``module:function`` name of a runner (it must be importable)."""
    if isinstance(runner, str):
        return runner
    module = getattr(runner, "__module__", None)
    qual = getattr(runner, "__qualname__", "")
    if not module or module == "__main__" or "<" in qual:
        raise ValueError(f"runner {runner!r} is not importable by name; define it at module level")
    return f"{module}:{qual}"


def resolve(runner: Runner | str) -> Runner:
    """The runner callable for a callable or a ``module:function`` name."""
    if not isinstance(runner, str):
        return runner
    return resolve_ref(runner)


def _no_progress(fraction: float) -> None:
    """A progress callback that ignores its argument."""


def train_group(task: GroupTask, progress: Progress = _no_progress) -> list[dict[str, Any]]:
    """Train ``task.seeds`` of one configuration in lockstep with its task kind's trainer (``agents.tasks``).

    The configuration is rebuilt from its flat keys and its hash checked against the
    cell's: a mismatch means this process runs different config code from the one that
    planned the grid, and its results would be stored under the wrong key. Held-out maps
    (``task.eval_maps``) are evaluated after training where the task kind has them.
    """
    from perdpp.agents import config as agent_config
    from perdpp.agents.tasks import task_kind

    cfg = agent_config.from_flat(task.config)
    got = agent_config.config_hash(cfg)
    if got != task.config_hash:
        raise RuntimeError(
            f"config hash mismatch: planned {task.config_hash[:12]}, rebuilt {got[:12]} "
            "(the worker runs different agents code from the driver)"
        )
    kind = task_kind(cfg)
    if task.eval_maps and not kind.heldout_eval:
        raise ValueError(f"held-out evaluation maps do not apply to env.kind={kind.name} configurations")

    def steps(done: int, total: int) -> None:
        progress(done / total if total else 1.0)

    from perdpp.agents.loop import train_group

    trained = train_group(cfg, list(task.seeds), progress=steps)
    results = [r.to_dict() for r in trained.results]
    if task.eval_maps:
        _evaluate_heldout(cfg, trained, results, task.eval_maps)
    return results


def _evaluate_heldout(
    cfg: ExperimentConfig, trained: TrainedGroup, results: list[dict[str, Any]], eval_maps: list[str]
) -> None:
    """Greedy rollouts of each trained seed on held-out maps, added to its result.

    Each result gains ``heldout`` (one record per map: success, length, turns,
    the oracle's optimum) and ``heldout_success`` (the share of held-out maps
    solved), reported apart from the training-map metrics.
    """
    from perdpp.agents.persist import evaluate_networks

    per_seed: dict[int, list[dict[str, Any]]] = {int(r["seed"]): [] for r in results}
    for mp in eval_maps:
        ev = evaluate_networks(cfg, trained.networks, map=mp)
        for rec in ev["seeds"]:
            per_seed[int(rec["seed"])].append(
                {
                    "map": ev["map"],
                    "map_digest": ev["map_digest"],
                    "success": rec["success_rate"],
                    "length": rec["mean_length"],
                    "turns": rec["mean_turns"],
                    "optimal_length": ev["optimal_length"],
                    "optimal_turns": ev["optimal_turns"],
                    "path": rec["path"],
                }
            )
    for r in results:
        recs = per_seed[int(r["seed"])]
        r["heldout"] = recs
        r["heldout_success"] = sum(x["success"] for x in recs) / len(recs) if recs else None
