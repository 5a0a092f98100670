"""The replay crossings' model: runs as step mechanism x sampler cells, grouped in strata.

A replay-crossing page (one that declares the ``crossing`` section, as the
``replay-*`` presets do) crosses step mechanisms (``agent.name``: dqn, nstep, elastic) with samplers (``sampler.name``).
Its unit of spread is the *stratum*: a paper map, or a generated family (the map name
before ``@``) whose maps are resampled too. :class:`Nested` holds one score per run
as stratum -> map -> seed values, and the two statistics the pages need take their
95% bootstrap CIs from it: resample maps within each stratum, then seeds within each
drawn map (on a paper map the one map is always drawn, so this is the usual
stratified bootstrap over seeds).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from perdpp.agents.config import sampler_label
from perdpp.bench import stats

#: Step mechanisms and samplers in page order (others a store holds follow, sorted).
STEPS: tuple[str, ...] = ("dqn", "nstep", "elastic")
SAMPLERS: tuple[str, ...] = (
    "uniform",
    "per",
    "per_rank",
    "laber",
    "per_laber",
    "dpp",
    "per_dpp[paper]",
    "per_dpp",
)


@dataclass(frozen=True)
class Score:
    """What a crossing compares runs by: a result field, its name on the page, and whether it is a rate
    (shown in %, comparable across maps) or a task's own number (a return, compared within its task only)."""

    key: str
    name: str
    rate: bool


#: Mazes: the final convergence success (a rate). Gymnasium tasks: the mean return of each seed's last 100
#: training episodes, CleanRL's and the MinAtar paper's score (returns, on each task's own scale).
MAZE_SCORE = Score("final_success", "final success", True)
GYM_SCORE = Score("last100_return", "last-100-episode return", False)


def is_gym(run: dict[str, Any]) -> bool:
    """A Gymnasium-task run (``env.kind = "gym"``)."""
    return run["config"].get("env.kind") == "gym"


def score_of(runs: Iterable[dict[str, Any]]) -> Score:
    """The score of a crossing's runs: :data:`GYM_SCORE` when they are Gymnasium-task runs."""
    return GYM_SCORE if any(is_gym(r) for r in runs) else MAZE_SCORE


def final(run: dict[str, Any]) -> float | None:
    """The run's score (:func:`score_of` for its own kind); None when it has none."""
    v = run["result"].get((GYM_SCORE if is_gym(run) else MAZE_SCORE).key)
    return None if v is None else float(v)


def crossing_runs(maze: Sequence[dict[str, Any]], gym: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The runs a crossing page crosses: its maze runs, or its Gymnasium-task runs when it has no maze run."""
    return list(maze) if maze else list(gym)


def step_of(run: dict[str, Any]) -> str:
    """The run's step mechanism: its learner, ``agent.name``."""
    return str(run["config"].get("agent.name"))


def sampler_of(run: dict[str, Any]) -> str:
    """The run's replay sampler as results name it (:func:`agents.config.sampler_label`)."""
    return sampler_label(run["config"])


def stratum_of(map_name: str) -> str:
    """A generated member's family (``rooms16@3`` -> ``rooms16``); a paper map is its own stratum."""
    return map_name.partition("@")[0]


def strata(maps: Iterable[str]) -> list[str]:
    """The strata of a page's maps, in the order the maps first reach them."""
    return list(dict.fromkeys(stratum_of(m) for m in maps))


def combo(step: str, sampler: str) -> str:
    """How a page names one combination: ``elastic:per_dpp``."""
    return f"{step}:{sampler}"


def ordered(values: Iterable[str], first: Sequence[str]) -> list[str]:
    """``values`` once each: those in ``first`` in its order, then the rest sorted."""
    have = set(values)
    return [v for v in first if v in have] + sorted(have - set(first))


@dataclass(frozen=True)
class Nested:
    """One score per run: ``data[stratum][map]`` is the seeds' scores (seed order)."""

    data: dict[str, dict[str, np.ndarray]]

    @property
    def n(self) -> int:
        return sum(len(v) for maps in self.data.values() for v in maps.values())

    def pooled(self) -> np.ndarray:
        return np.concatenate([v for maps in self.data.values() for v in maps.values()]) if self.n else np.array([])

    def strata(self) -> list[str]:
        return list(self.data)

    def only(self, strata: Iterable[str]) -> Nested:
        keep = set(strata)
        return Nested({s: m for s, m in self.data.items() if s in keep})


def nested(
    runs: Iterable[dict[str, Any]], score: Callable[[dict[str, Any]], float | None], *, by_step: bool = False
) -> Nested:
    """``score(run)`` per run, as stratum -> map -> values; runs scoring None are left out.

    ``by_step``: each step mechanism's runs are strata of their own (``"nstep sparse16"``), so
    a comparison pooled over step mechanisms compares runs of the same mechanism only.
    """
    data: dict[str, dict[str, list[float]]] = {}
    for r in sorted(runs, key=lambda r: int(r["seed"])):
        v = score(r)
        if v is None or v != v:
            continue
        key = f"{step_of(r)} {stratum_of(r['map'])}" if by_step else stratum_of(r["map"])
        data.setdefault(key, {}).setdefault(r["map"], []).append(float(v))
    return Nested({s: {m: np.asarray(v) for m, v in maps.items()} for s, maps in data.items()})


def _rectangle(maps: dict[str, np.ndarray]) -> np.ndarray:
    """A stratum's (maps, seeds) matrix; maps with more seeds than the fewest keep their first ones."""
    k = min(len(v) for v in maps.values())
    return np.stack([v[:k] for v in maps.values()])


def _draw(rng: np.random.Generator, mat: np.ndarray, reps: int, maps_idx: np.ndarray | None = None) -> np.ndarray:
    """(reps, maps, seeds) resample of a (maps, seeds) matrix: maps first (or as given), then seeds per map."""
    m, s = mat.shape
    mi = rng.integers(0, m, size=(reps, m)) if maps_idx is None else maps_idx
    si = rng.integers(0, s, size=(reps, m, s))
    return mat[mi[:, :, None], si]


def iqm_ci(
    scores: Nested, *, reps: int = stats.DEFAULT_REPS, seed: int = 0, confidence: float = stats.DEFAULT_CONFIDENCE
) -> stats.Interval:
    """IQM of every run's score pooled, with the nested stratified-bootstrap CI.

    NaN interval when there are no scores; the point alone when no stratum has two runs.
    """
    if scores.n == 0:
        return stats.Interval(float("nan"), float("nan"), float("nan"))
    point = stats.iqm(scores.pooled())
    mats = [_rectangle(maps) for maps in scores.data.values()]
    if all(m.size < 2 for m in mats):
        return stats.Interval(point, point, point)
    rng = np.random.default_rng(seed)
    draws = np.concatenate([_draw(rng, m, reps).reshape(reps, -1) for m in mats], axis=1)
    tail = (1.0 - confidence) / 2.0 * 100.0
    cut = int(0.25 * draws.shape[1])
    replicates = np.sort(draws, axis=1)[:, cut : draws.shape[1] - cut].mean(axis=1)  # stats.iqm per row
    low, high = np.percentile(replicates, [tail, 100.0 - tail])
    return stats.Interval(point, float(low), float(high))


def _p_greater(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 per map: ``x`` (..., maps, m), ``y`` (..., maps, n) -> (..., maps)."""
    diff = x[..., :, None] - y[..., None, :]
    return (diff > 0).mean(axis=(-2, -1)) + 0.5 * (diff == 0).mean(axis=(-2, -1))


def poi(
    x: Nested, y: Nested, *, reps: int = stats.DEFAULT_REPS, seed: int = 0, confidence: float = stats.DEFAULT_CONFIDENCE
) -> stats.Interval:
    """Probability of improvement of X over Y: per map, the chance a random seed of X beats one of Y
    (ties half); averaged over the maps of a stratum, then over strata.

    Only maps both have count. The CI draws the same maps for X and Y within each stratum (map
    difficulty is shared) and their seeds independently. NaN when they share no map.
    """
    common = {s: [m for m in x.data[s] if m in y.data.get(s, {})] for s in x.data if s in y.data}
    common = {s: ms for s, ms in common.items() if ms}
    if not common:
        return stats.Interval(float("nan"), float("nan"), float("nan"))
    xs = {s: _rectangle({m: x.data[s][m] for m in ms}) for s, ms in common.items()}
    ys = {s: _rectangle({m: y.data[s][m] for m in ms}) for s, ms in common.items()}
    point = float(np.mean([_p_greater(xs[s], ys[s]).mean() for s in common]))
    if all(xs[s].size < 2 and ys[s].size < 2 for s in common):
        return stats.Interval(point, point, point)
    rng = np.random.default_rng(seed)
    per_stratum = []
    for s in common:
        mi = rng.integers(0, xs[s].shape[0], size=(reps, xs[s].shape[0]))
        per_stratum.append(_p_greater(_draw(rng, xs[s], reps, mi), _draw(rng, ys[s], reps, mi)).mean(axis=1))
    tail = (1.0 - confidence) / 2.0 * 100.0
    low, high = np.percentile(np.mean(per_stratum, axis=0), [tail, 100.0 - tail])
    return stats.Interval(point, float(low), float(high))


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman's rank correlation of paired values (average ranks for ties); NaN below 3 pairs or no spread."""
    a, b = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    keep = ~(np.isnan(a) | np.isnan(b))
    a, b = a[keep], b[keep]
    if a.size < 3:
        return float("nan")
    ra, rb = _ranks(a), _ranks(b)
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def _ranks(v: np.ndarray) -> np.ndarray:
    order = np.argsort(v, kind="stable")
    ranks = np.empty(v.size)
    ranks[order] = np.arange(1, v.size + 1)
    for val in np.unique(v):
        hit = v == val
        if hit.sum() > 1:
            ranks[hit] = ranks[hit].mean()
    return ranks


def is_crossing(runs: Sequence[dict[str, Any]]) -> bool:
    """True when the runs compare at least two samplers, under one step mechanism or several."""
    return len({sampler_of(r) for r in runs}) >= 2


def cells(runs: Iterable[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """Runs by (step, sampler), in page order."""
    by: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in runs:
        by.setdefault((step_of(r), sampler_of(r)), []).append(r)
    steps = ordered((k[0] for k in by), STEPS)
    samplers = ordered((k[1] for k in by), SAMPLERS)
    return {(st, sa): by[(st, sa)] for st in steps for sa in samplers if (st, sa) in by}


def curve_mean(run: dict[str, Any], key: str, epochs: slice | None = None) -> float | None:
    """The mean of a per-epoch curve key over ``epochs`` (all), values present only; None when none is."""
    curve = run["result"].get("curve") or []
    vals = [e.get(key) for e in (curve[epochs] if epochs is not None else curve)]
    vals = [float(v) for v in vals if v is not None and v == v]
    return float(np.mean(vals)) if vals else None
