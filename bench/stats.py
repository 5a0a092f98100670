"""Interval estimates over seeds, following rliable (Agarwal et al., 2021).

Scores are arrays of shape ``(runs, tasks)``: one row per seed, one column per
map. A single map is a ``(runs,)`` array, treated as one task. Every estimate
comes with a 95% percentile confidence interval from a *stratified* bootstrap:
runs are resampled with replacement separately within each task, so every
replicate keeps every task, exactly as rliable's ``StratifiedBootstrap`` does.

All randomness comes from one ``np.random.Generator`` seeded by ``seed``, so a
leaderboard regenerated from the same store shows the same intervals.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

#: Bootstrap replicates. rliable uses 50,000 for its figures; 5,000 puts the
#: Monte-Carlo error of a 95% percentile bound well under a percentage point on
#: 10 seeds while keeping a leaderboard of dozens of cells to a few seconds.
DEFAULT_REPS = 5000
DEFAULT_CONFIDENCE = 0.95


@dataclass(frozen=True)
class Interval:
    """A point estimate with the ends of its confidence interval."""

    point: float
    low: float
    high: float

    def contains(self, value: float) -> bool:
        """True when ``value`` lies inside the closed interval."""
        return bool(self.low <= value <= self.high)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def _as_matrix(scores: np.ndarray | list) -> np.ndarray:
    """Coerce scores to a float ``(runs, tasks)`` matrix (a vector is one task)."""
    arr = np.asarray(scores, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"scores must be a non-empty (runs,) or (runs, tasks) array, got shape {arr.shape}")
    return arr


def iqm(scores: np.ndarray | list) -> float:
    """Interquartile mean of all scores pooled: the mean of the middle 50%.

    Matches ``scipy.stats.trim_mean(x, 0.25, axis=None)`` (rliable's IQM): after
    sorting, ``floor(0.25 n)`` values are dropped from each end. Robust to an
    outlier seed, yet far less noisy than the median on few runs.
    """
    flat = np.sort(np.asarray(scores, dtype=float).ravel())
    if flat.size == 0:
        raise ValueError("iqm of an empty array")
    cut = int(0.25 * flat.size)
    return float(flat[cut : flat.size - cut].mean())


def mean(scores: np.ndarray | list) -> float:
    """Mean of all scores pooled."""
    return float(np.mean(np.asarray(scores, dtype=float)))


def _stratified_indices(rng: np.random.Generator, runs: int, tasks: int, reps: int) -> np.ndarray:
    """Bootstrap row indices, shape ``(reps, runs, tasks)``, drawn per task."""
    return rng.integers(0, runs, size=(reps, runs, tasks))


def _percentile_interval(point: float, replicates: np.ndarray, confidence: float) -> Interval:
    tail = (1.0 - confidence) / 2.0 * 100.0
    low, high = np.percentile(replicates, [tail, 100.0 - tail])
    return Interval(float(point), float(low), float(high))


def bootstrap_ci(
    scores: np.ndarray | list,
    statistic: Callable[[np.ndarray], float] = iqm,
    *,
    reps: int = DEFAULT_REPS,
    confidence: float = DEFAULT_CONFIDENCE,
    seed: int = 0,
) -> Interval:
    """Percentile CI of ``statistic`` under the stratified bootstrap.

    ``statistic`` receives a ``(runs, tasks)`` matrix and returns a float. With a
    single run there is nothing to resample: the interval collapses to the point.
    """
    mat = _as_matrix(scores)
    point = statistic(mat)
    runs, tasks = mat.shape
    if runs == 1:
        return Interval(point, point, point)
    rng = np.random.default_rng(seed)
    idx = _stratified_indices(rng, runs, tasks, reps)
    cols = np.arange(tasks)[None, None, :]
    samples = mat[idx, cols]  # (reps, runs, tasks)
    if statistic is iqm:
        replicates = _iqm_rows(samples.reshape(reps, -1))
    elif statistic is mean:
        replicates = samples.reshape(reps, -1).mean(axis=1)
    else:
        replicates = np.array([statistic(s) for s in samples])
    return _percentile_interval(point, replicates, confidence)


def _iqm_rows(rows: np.ndarray) -> np.ndarray:
    """IQM of each row of a 2-D array, vectorised (the bootstrap's hot loop)."""
    n = rows.shape[1]
    cut = int(0.25 * n)
    srt = np.sort(rows, axis=1)
    return srt[:, cut : n - cut].mean(axis=1)


def iqm_ci(scores: np.ndarray | list, **kwargs: float) -> Interval:
    """IQM with its stratified-bootstrap CI."""
    return bootstrap_ci(scores, iqm, **kwargs)  # type: ignore[arg-type]


def mean_ci(scores: np.ndarray | list, **kwargs: float) -> Interval:
    """Mean with its stratified-bootstrap CI."""
    return bootstrap_ci(scores, mean, **kwargs)  # type: ignore[arg-type]


def _prob_greater(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + 0.5 P(X = Y) per task, batched over leading axes.

    ``x``: (..., m, tasks), ``y``: (..., n, tasks) -> (..., tasks). This is the
    Mann-Whitney U statistic divided by ``m n``, rliable's per-task term.
    """
    diff = x[..., :, None, :] - y[..., None, :, :]
    return (diff > 0).mean(axis=(-3, -2)) + 0.5 * (diff == 0).mean(axis=(-3, -2))


def probability_of_improvement(
    x: np.ndarray | list,
    y: np.ndarray | list,
    *,
    reps: int = DEFAULT_REPS,
    confidence: float = DEFAULT_CONFIDENCE,
    seed: int = 0,
) -> Interval:
    """P(X > Y): the chance a random run of X beats a random run of Y, task-averaged.

    ``x`` and ``y`` are ``(runs, tasks)`` with the same tasks (run counts may
    differ). 1.0 when every run of X beats every run of Y, 0.5 when they are
    indistinguishable. The CI resamples the runs of X and of Y independently
    within each task (rliable's ``StratifiedIndependentBootstrap``).
    """
    xm, ym = _as_matrix(x), _as_matrix(y)
    if xm.shape[1] != ym.shape[1]:
        raise ValueError(f"x and y must cover the same tasks: {xm.shape[1]} vs {ym.shape[1]}")
    point = float(_prob_greater(xm, ym).mean())
    if xm.shape[0] == 1 and ym.shape[0] == 1:
        return Interval(point, point, point)
    rng = np.random.default_rng(seed)
    tasks = xm.shape[1]
    cols = np.arange(tasks)[None, None, :]
    replicates = np.empty(reps)
    # Chunks bound the (chunk, m, n, tasks) comparison tensor's memory.
    chunk = max(1, 2_000_000 // max(1, xm.shape[0] * ym.shape[0] * tasks))
    for start in range(0, reps, chunk):
        k = min(chunk, reps - start)
        xs = xm[_stratified_indices(rng, xm.shape[0], tasks, k), cols]
        ys = ym[_stratified_indices(rng, ym.shape[0], tasks, k), cols]
        replicates[start : start + k] = _prob_greater(xs, ys).mean(axis=-1)
    return _percentile_interval(point, replicates, confidence)


@dataclass(frozen=True)
class Profile:
    """A performance profile: the share of runs scoring above each threshold."""

    taus: list[float]
    fraction: list[float]
    low: list[float]
    high: list[float]

    def to_dict(self) -> dict[str, list[float]]:
        return asdict(self)


def performance_profile(
    scores: np.ndarray | list,
    taus: np.ndarray | list,
    *,
    reps: int = DEFAULT_REPS,
    confidence: float = DEFAULT_CONFIDENCE,
    seed: int = 0,
) -> Profile:
    """Run-score distribution: fraction of (run, task) scores strictly above tau.

    The curve rliable plots instead of a table of means; its band is the
    stratified-bootstrap percentile interval at each tau.
    """
    mat = _as_matrix(scores)
    t = np.asarray(taus, dtype=float)
    point = (mat.ravel()[None, :] > t[:, None]).mean(axis=1)
    runs, tasks = mat.shape
    if runs == 1:
        return Profile(t.tolist(), point.tolist(), point.tolist(), point.tolist())
    rng = np.random.default_rng(seed)
    samples = mat[_stratified_indices(rng, runs, tasks, reps), np.arange(tasks)[None, None, :]]
    flat = samples.reshape(reps, -1)
    reps_frac = (flat[:, None, :] > t[None, :, None]).mean(axis=2)  # (reps, taus)
    tail = (1.0 - confidence) / 2.0 * 100.0
    low, high = np.percentile(reps_frac, [tail, 100.0 - tail], axis=0)
    return Profile(t.tolist(), point.tolist(), low.tolist(), high.tolist())


def normalise(scores: np.ndarray | list, low: np.ndarray | list | float, high: np.ndarray | list | float) -> np.ndarray:
    """Per-task min-max normalisation: ``(score - low) / (high - low)`` per column.

    ``low`` and ``high`` are scalars or one value per task. A task whose range
    is empty normalises to 0 where the score equals ``low`` (nothing to separate).
    """
    mat = _as_matrix(scores)
    lo = np.broadcast_to(np.asarray(low, dtype=float), (mat.shape[1],))
    hi = np.broadcast_to(np.asarray(high, dtype=float), (mat.shape[1],))
    span = hi - lo
    safe = np.where(span > 0, span, 1.0)
    return np.where(span > 0, (mat - lo) / safe, 0.0)


def aggregate_iqm(
    per_task: list[np.ndarray | list],
    low: np.ndarray | list | float,
    high: np.ndarray | list | float,
    **kwargs: float,
) -> Interval:
    """IQM over tasks of per-task normalised scores, with its stratified CI.

    ``per_task`` holds one array of run scores per task; tasks may have
    different run counts, so each is normalised and bootstrapped within itself
    and the pooled IQM is taken over the concatenation, as rliable does.
    """
    if not per_task:
        raise ValueError("aggregate_iqm needs at least one task")
    counts = {len(np.asarray(t)) for t in per_task}
    lo = np.broadcast_to(np.asarray(low, dtype=float), (len(per_task),))
    hi = np.broadcast_to(np.asarray(high, dtype=float), (len(per_task),))
    normed = [normalise(np.asarray(t, dtype=float), lo[i], hi[i])[:, 0] for i, t in enumerate(per_task)]
    if len(counts) == 1:
        return iqm_ci(np.stack(normed, axis=1), **kwargs)
    # Ragged run counts: resample each task separately, then pool.
    reps = int(kwargs.get("reps", DEFAULT_REPS))
    confidence = float(kwargs.get("confidence", DEFAULT_CONFIDENCE))
    rng = np.random.default_rng(int(kwargs.get("seed", 0)))
    point = iqm(np.concatenate(normed))
    pooled = np.concatenate([t[rng.integers(0, len(t), size=(reps, len(t)))] for t in normed], axis=1)
    return _percentile_interval(point, _iqm_rows(pooled), confidence)
