"""Per-epoch diagnostics of what a sampler fed the learner: diversity, reuse, coverage.

Measured on the minibatches the learner trains on (``Batch`` from ``sample``, one
row per seed), per seed, over the updates of one epoch. Five keys per seed:

``batch_spread``
    Mean pairwise Euclidean distance of the minibatch's features, averaged over
    the epoch's measured updates.
``batch_logdet``
    ``log det (L + 1e-6 I)`` of the minibatch's kernel, averaged likewise.
    ``L_ij = exp(-||x_i - x_j||^2 / (2 h^2))``, per_dpp's diversity kernel (q = 1,
    :mod:`samplers.greedy_map`). The jitter ``1e-6`` keeps the determinant finite:
    a sampler that draws with replacement repeats transitions, and in a
    deterministic maze two slots holding the same (cell, action) are identical
    transitions; each such duplicate then costs about ``log 1e-6 = -13.8``, so
    the value still ranks duplicates as the least diverse. The value is <= 0.
``reuse_top1``
    Share of the epoch's draws that went to the most-drawn 1% (at least one) of
    the transitions held at the epoch's end. A draw is one minibatch entry; a
    transition is a slot with its write count (generation), so draws of a slot
    that has since been overwritten count for neither the draws nor the
    transitions. Uniform replay of D draws over N transitions gives about
    ``0.01 + a few sqrt(D / N) / D``; concentration on a few transitions gives more.
``reuse_gini``
    Gini coefficient of the draw counts over those held transitions (zeros
    included): 0 when every transition was drawn equally often, towards 1 when
    a few took all draws.
``start_cells``
    Distinct start cells among the epoch's drawn transitions. The cell is read
    from the stored observation's goal offset (columns 0 and 1,
    ``envs.dynamics.observation_table``), which names one cell for a map's one
    goal; in the multi-agent observation (wider than ``envs.multi.observation.ID_START``)
    the agent's identity is part of the key, so it counts distinct (agent, cell) pairs.
    None where the observations are not maze cells (``cells=False``: a Gymnasium task).
``inclusion_cv``
    How far the sampler's importance weights are from correcting what it drew, over
    the transitions held throughout the epoch (in the buffer at its start and not
    overwritten): each transition's IS-corrected inclusion is the sum, over its draws,
    of ``w ** (1 / beta)`` (``beta`` the sampler's exponent at that draw,
    :meth:`samplers.Sampler.weight_exponent`: the full correction of a draw); the value is
    the coefficient of variation of those sums. A rule whose weights correct its
    draws exactly makes every sum equal in expectation, so what remains is the noise of
    the draws: for uniform replay of D draws over N transitions about ``sqrt(N / D)``.
    Weights that leave part of the selection uncorrected add the spread of what they miss.
``never_drawn``
    Share of the transitions held throughout the epoch that it never drew.
``first_pick_lowest``
    per_dpp only (None for other rules): share of the epoch's calls whose first greedy
    pick was the lowest-slot candidate; with ties broken at random about
    ``1 / distinct candidates``, 1 when ties go by slot.
``keep_centroid_corr``
    per_dpp only: Pearson correlation, over the epoch's candidates, between a
    candidate's distance from its candidate batch's feature centroid and its being kept.

The reference kernel: every sampler is measured with the same features as
per_dpp's (``[s, s', r, onehot(a)]``, :mod:`samplers.features`, with one one-hot
column per action of the buffer), but standardised and with a bandwidth fixed
once per run, not per batch, so that values compare across samplers: at the
run's first update, the mean and standard deviation of each feature over every
transition the seed's buffer then holds (a feature constant there gets weight 0,
as per_dpp treats a constant feature), and the bandwidth ``h`` the median
pairwise distance of those standardised features
(:func:`samplers.greedy_map.median_pairwise_distance_t`: exact up to 128
transitions, else 8192 pairs of a fixed sequence). No random draw is made, so
training is untouched; and since what a buffer holds before the first update
depends on the seed and the step mechanism alone, every sampler of one seed and
step mechanism is measured with the same kernel.

Cost: the diversity kernel is O(B^2 F + B^3) per seed (its ``exp`` is
:mod:`samplers.ieee_math`'s, as in per_dpp's kernel rows); it runs on every
:data:`DIVERSITY_EVERY`-th update of the run (8; the first update included), so
``batch_spread`` and ``batch_logdet`` average the epoch's measured batches. The
reuse counts and the cells take every update. Before the first update every key
is None; a value that cannot be formed (no draw of a held transition) is None.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from perdpp.envs.multi.observation import ID_START
from perdpp.samplers.batch import Batch
from perdpp.samplers.greedy_map import median_pairwise_distance_t
from perdpp.samplers.ieee_math import exp_nonpositive_scalar, log_scalar, pow_scalar
from perdpp.samplers.storage import ACTION, GENERATION, RingStorage

KEYS = (
    "batch_spread",
    "batch_logdet",
    "reuse_top1",
    "reuse_gini",
    "start_cells",
    "inclusion_cv",
    "never_drawn",
    "first_pick_lowest",
    "keep_centroid_corr",
)

#: Added to the kernel's diagonal before the log-determinant (see the module docstring).
LOGDET_JITTER = 1e-6

#: The diversity kernel runs on every k-th update: for 10 seeds of batch 32 it costs ~100 us,
#: several times the rest of the diagnostics' update; every 8th still averages an epoch of
#: 500 updates over 63 batches per seed.
DIVERSITY_EVERY = 8

#: The most-drawn share of held transitions whose draws ``reuse_top1`` reports.
TOP_SHARE = 0.01


def reference_scale(
    rec: np.ndarray, meta: np.ndarray, d: int, n: int, n_actions: int
) -> tuple[np.ndarray, np.ndarray, float]:
    """``(mean, scale, bandwidth)`` of the reference kernel from one buffer's first ``n`` slots.

    ``rec`` float32 [>= n, >= 2 d + 1], ``meta`` int64 [C, 4] of one group: a float32 ``RingStorage``'s
    ``rec[s]``, or ``transition_rows(s, n)`` of either layout.
    Features ``[s, s', r, onehot(a)]``, F = 2 d + 1 + ``n_actions``; ``scale`` is
    ``1 / std`` (0 where the feature is constant, per_dpp's rule in
    :func:`samplers.features.standardise_rows`). O(n F) plus the median's pairs.
    """
    x = _raw_features(rec[:n, : 2 * d + 1], meta[:n, ACTION], n_actions)
    mean = x.mean(axis=0)
    std = x.std(axis=0)
    constant = std <= 1e-12 * np.maximum(1.0, np.abs(mean))
    scale = np.where(constant, 0.0, 1.0 / np.where(constant, 1.0, std))
    xt = np.ascontiguousarray(((x - mean) * scale).T)
    return mean, scale, float(median_pairwise_distance_t(xt))


def _raw_features(rows: np.ndarray, actions: np.ndarray, n_actions: int) -> np.ndarray:
    """float64 [n, 2D + 1 + A]: stored ``[s, s', r]`` then the one-hot action."""
    n = rows.shape[0]
    x = np.zeros((n, rows.shape[1] + n_actions), dtype=np.float64)
    x[:, : rows.shape[1]] = rows
    ok = (actions >= 0) & (actions < n_actions)
    x[np.flatnonzero(ok), rows.shape[1] + actions[ok]] = 1.0
    return x


@njit(cache=True)
def batch_diversity(
    obs, next_obs, rewards, actions, mean, scale, bandwidth, jitter, spread, logdet
):  # pragma: no cover - numba
    """Per group s: ``spread[s]`` mean pairwise distance, ``logdet[s]`` of ``L + jitter I``.

    ``obs``/``next_obs`` float32 [S, B, D], ``rewards`` float32 [S, B], ``actions``
    int64 [S, B]; ``mean``/``scale`` float64 [S, F] (F = 2 D + 1 + A) standardise
    group s's features ``[s, s', r, onehot(a)]``, ``(x - mean[s]) * scale[s]``;
    ``L_ij = exp(-||x_i - x_j||^2 / (2 h_s^2))`` with ``h_s = bandwidth[s]``.
    ``logdet[s]`` is NaN if the Cholesky factorisation breaks down (not positive
    definite in floating point). Needs B >= 2. O(S (B^2 F + B^3)).
    """
    num_groups, b, d = obs.shape
    f = mean.shape[1]
    n_act = f - 2 * d - 1
    xt = np.empty((f, b), dtype=np.float64)  # features by row, so the distance loops run over contiguous j
    lk = np.empty((b, b), dtype=np.float64)
    row = np.empty(b, dtype=np.float64)
    pairs = b * (b - 1) / 2.0
    for s in range(num_groups):
        g = -1.0 / (2.0 * bandwidth[s] * bandwidth[s])
        mu = mean[s]
        sc = scale[s]
        for c in range(d):
            for i in range(b):
                xt[c, i] = (obs[s, i, c] - mu[c]) * sc[c]
                xt[d + c, i] = (next_obs[s, i, c] - mu[d + c]) * sc[d + c]
        for i in range(b):
            xt[2 * d, i] = (rewards[s, i] - mu[2 * d]) * sc[2 * d]
        for c in range(n_act):
            r = 2 * d + 1 + c
            for i in range(b):
                hot = 1.0 if actions[s, i] == c else 0.0
                xt[r, i] = (hot - mu[r]) * sc[r]
        total = 0.0
        for i in range(b):
            lk[i, i] = 1.0 + jitter
            for j in range(i):
                row[j] = 0.0
            for c in range(f):
                xi = xt[c, i]
                for j in range(i):
                    u = xt[c, j] - xi
                    row[j] += u * u
            # Separate loops: the kernel row and the square roots vectorise; only the sum runs in order.
            for j in range(i):
                lk[i, j] = exp_nonpositive_scalar(g * row[j])
            for j in range(i):
                row[j] = np.sqrt(row[j])
            for j in range(i):
                total += row[j]
        spread[s] = total / pairs
        for i in range(b):  # the upper triangle, which the factorisation below works on
            for j in range(i):
                lk[j, i] = lk[i, j]
        # Right-looking Cholesky L = U^T U on the upper triangle, by rows: each update is a
        # contiguous row operation with no reduction, so it vectorises. log det = 2 sum log U_jj.
        ld = 0.0
        for j in range(b):
            v = lk[j, j]
            if not v > 0.0:
                ld = np.nan
                break
            dj = np.sqrt(v)
            ld += 2.0 * log_scalar(dj)
            inv = 1.0 / dj
            for c in range(j + 1, b):
                lk[j, c] *= inv
            for r in range(j + 1, b):
                u = lk[j, r]
                for c in range(r, b):
                    lk[r, c] -= u * lk[j, c]
        logdet[s] = ld


@njit(cache=True)
def add_corrected(indices, generations, weights, inv_exponent, draws, corrected):  # pragma: no cover - numba
    """Count each draw of ``indices`` [S, B] in ``draws[s, slot, 0]`` (int64 [S, C, 2]) and add its
    ``weights[s, k] ** inv_exponent`` to ``corrected[s, slot]`` (float64 [S, C]).

    ``draws[s, slot, 1]`` is the generation the count belongs to; a draw of a slot written since
    restarts its count (it is another transition), and the sum restarts with the count (a slot's
    first draw of the epoch, or of a new transition). Count and generation side by side: one cache
    line per draw. The power is ``samplers.ieee_math``'s. O(S B)."""
    num_groups, b = indices.shape
    for s in range(num_groups):
        for k in range(b):
            slot = indices[s, k]
            if draws[s, slot, 1] != generations[s, k]:
                draws[s, slot, 1] = generations[s, k]
                draws[s, slot, 0] = 0
            if draws[s, slot, 0] == 0:
                corrected[s, slot] = 0.0
            draws[s, slot, 0] += 1
            w = np.float64(weights[s, k])
            corrected[s, slot] += w if inv_exponent == 1.0 else pow_scalar(w, inv_exponent)


def coefficient_of_variation(x: np.ndarray) -> float | None:
    """Population standard deviation over the mean of ``x`` [N] (in-order sums); None if N = 0 or the mean is 0."""
    n = x.shape[0]
    if n == 0:
        return None
    mean = float(np.cumsum(x)[-1]) / n
    if not mean > 0.0:
        return None
    dev = x - mean
    return float(np.sqrt(float(np.cumsum(dev * dev)[-1]) / n) / mean)


def keep_correlation(sums: np.ndarray) -> float | None:
    """Pearson correlation from the sums ``n, sx, sy, sxx, syy, sxy``; None when n < 2 or a variance is 0."""
    n, sx, sy, sxx, syy, sxy = (float(v) for v in sums)
    if n < 2:
        return None
    vx, vy = sxx / n - (sx / n) ** 2, syy / n - (sy / n) ** 2
    if not (vx > 0.0 and vy > 0.0):
        return None
    return float((sxy / n - sx / n * sy / n) / np.sqrt(vx * vy))


@njit(cache=True)
def cell_keys(obs, id_start, out):  # pragma: no cover - numba
    """``out[s, k]`` int64: a key naming the start cell (and agent) of observation ``obs[s, k]`` [S, B, D].

    The goal offset (columns 0 and 1, multiples of ``1 / (W - 1)`` and
    ``1 / (H - 1)`` in [-1, 1]) rounded to 2**-24, so any two cells of a map up to
    2**24 wide get different keys; when ``D > id_start`` (the multi-agent
    observation) the agent's identity (the argmax of columns ``id_start:``) goes
    in the bits above. O(S B (D - id_start)).
    """
    num_groups, b, d = obs.shape
    half = 1 << 25
    for s in range(num_groups):
        for k in range(b):
            ox = np.int64(np.round(obs[s, k, 0] * 16777216.0)) + half
            oy = np.int64(np.round(obs[s, k, 1] * 16777216.0)) + half
            agent = 0
            if d > id_start:
                top = obs[s, k, id_start]
                for c in range(id_start + 1, d):
                    if obs[s, k, c] > top:
                        top = obs[s, k, c]
                        agent = c - id_start
            out[s, k] = (np.int64(agent) << 52) | (ox << 26) | oy


def gini(counts: np.ndarray) -> float | None:
    """Gini coefficient of non-negative ``counts`` [N]; None when N = 0 or every count is 0."""
    n = counts.shape[0]
    total = float(counts.sum())
    if n == 0 or total <= 0.0:
        return None
    x = np.sort(counts.astype(np.float64))
    ranks = np.arange(1, n + 1, dtype=np.float64)
    weighted = float(np.cumsum(ranks * x)[-1])  # in order: a BLAS dot sums in a per-CPU order
    return float(2.0 * weighted / (n * total) - (n + 1.0) / n)


def top_share(counts: np.ndarray, share: float = TOP_SHARE) -> float | None:
    """Share of ``sum(counts)`` held by the ``ceil(share * N)`` (>= 1) largest counts; None if nothing was drawn."""
    n = counts.shape[0]
    total = float(counts.sum())
    if n == 0 or total <= 0.0:
        return None
    top = max(1, math.ceil(share * n))
    return float(np.partition(counts, n - top)[n - top :].sum() / total)


def _mean_finite(values: np.ndarray) -> float | None:
    """Mean of the finite entries of ``values`` [N]; None if there are none."""
    ok = values[np.isfinite(values)]
    return float(ok.mean()) if ok.size else None


class SamplerDiagnostics:
    """Per-seed accumulators of one run's epoch: :meth:`observe` every update, :meth:`close_epoch` per epoch.

    Per update only numba kernels run, writing into preallocated arrays (draw
    counts per slot; cell keys and diversity values per update, grown by
    doubling); the epoch's reductions happen in :meth:`close_epoch`.
    """

    def __init__(
        self,
        storage: RingStorage,
        num_actions: int | None,
        diversity_every: int = DIVERSITY_EVERY,
        *,
        cells: bool = True,
    ) -> None:
        if diversity_every < 1:
            raise ValueError(f"diversity_every must be >= 1, got {diversity_every}")
        self.storage = storage
        self.num_actions = num_actions
        self.cells = bool(cells)  # maze observations: count start cells (else start_cells is None)
        self.diversity_every = int(diversity_every)
        s, c = storage.num_groups, storage.capacity
        self.draws = np.zeros((s, c, 2), dtype=np.int64)  # [..., 0] count, [..., 1] its generation
        self.draws[..., 1] = -1
        self.corrected = np.zeros((s, c), dtype=np.float64)  # IS-corrected inclusion of the counted draws
        self._start_size = storage.size.copy()  # the epoch's start: what was held then
        self._start_gen = storage.meta[:, :, GENERATION].copy()
        self._selection_last: dict[str, np.ndarray] = {}
        self.reference: list[tuple[np.ndarray, np.ndarray, float]] | None = None
        self.updates = 0  # over the run: which updates the diversity kernel measures
        self._epoch_updates = 0
        self._keys = np.empty((0, s, 0), dtype=np.int64)  # [update, S, B]
        self._spread = np.empty((0, s))  # [measured update, S]
        self._logdet = np.empty((0, s))
        self._measured = 0

    def _build_reference(self) -> None:
        st = self.storage
        d = st.obs_dim
        sizes = st.size
        n_act = self.num_actions
        if n_act is None:  # a buffer that takes any action: the ones held at the first update
            n_act = int(max(st.meta[s, : sizes[s], ACTION].max() for s in range(st.num_groups))) + 1
        self.reference = [
            reference_scale(st.transition_rows(s, int(sizes[s])), st.meta[s], d, int(sizes[s]), n_act)
            for s in range(st.num_groups)
        ]
        self._mean = np.stack([r[0] for r in self.reference])
        self._scale = np.stack([r[1] for r in self.reference])
        self._bandwidth = np.array([r[2] for r in self.reference])

    @staticmethod
    def _grown(a: np.ndarray, need: int, shape: tuple[int, ...]) -> np.ndarray:
        """``a`` [N, ...] with room for ``need`` rows (doubling), rows past the old ones uninitialised."""
        if a.shape[0] >= need and a.shape[1:] == shape:
            return a
        out = np.empty((max(need, 2 * a.shape[0]),) + shape, dtype=a.dtype)
        if a.shape[1:] == shape:
            out[: a.shape[0]] = a
        return out

    def observe(self, batch: Batch, weight_exponent: float = 1.0) -> None:
        """Account for one update's grouped minibatch ``[S, B, ...]`` (read only), drawn by a sampler whose
        weights ``w`` give the full IS correction as ``w ** (1 / weight_exponent)``."""
        if self.reference is None:
            self._build_reference()
        num, b = batch.indices.shape
        inv = 1.0 / weight_exponent if weight_exponent > 0.0 else 0.0  # beta 0: no correction, count draws
        add_corrected(batch.indices, batch.generations, batch.weights, inv, self.draws, self.corrected)
        u = self._epoch_updates
        if u >= self._keys.shape[0] or self._keys.shape[2] != b:
            self._keys = self._grown(self._keys, u + 1, (num, b))
        if self.cells:
            cell_keys(batch.obs, ID_START, self._keys[u])
        if self.updates % self.diversity_every == 0 and b >= 2:
            m = self._measured
            if m >= self._spread.shape[0]:
                self._spread = self._grown(self._spread, m + 1, (num,))
                self._logdet = self._grown(self._logdet, m + 1, (num,))
            batch_diversity(
                batch.obs,
                batch.next_obs,
                batch.rewards,
                batch.actions,
                self._mean,
                self._scale,
                self._bandwidth,
                LOGDET_JITTER,
                self._spread[m],
                self._logdet[m],
            )
            self._measured = m + 1
        self.updates += 1
        self._epoch_updates = u + 1

    def close_epoch(self, sampler_stats: dict | None = None) -> list[dict[str, float | None]]:
        """One dict per seed with :data:`KEYS` for the epoch's updates; resets the epoch's accumulators.

        ``sampler_stats``: the sampler's ``stats()`` now (per_dpp's selection counters are read from it,
        as differences from the last epoch's)."""
        st = self.storage
        out: list[dict[str, float | None]] = []
        u, m = self._epoch_updates, self._measured
        selection = self._selection_epoch(sampler_stats or {})
        for s in range(st.num_groups):
            if u == 0:
                out.append(dict.fromkeys(KEYS))
                continue
            n = int(st.size[s])
            current = self.draws[s, :n, 1] == st.meta[s, :n, GENERATION]
            held = self.draws[s, :n, 0] * current
            n0 = int(self._start_size[s])
            whole = st.meta[s, :n0, GENERATION] == self._start_gen[s, :n0]  # held throughout the epoch
            drawn = current[:n0] & whole & (self.draws[s, :n0, 0] > 0)  # a sum from an earlier epoch is stale
            totals = np.where(drawn, self.corrected[s, :n0], 0.0)[whole]
            counts = np.where(drawn, self.draws[s, :n0, 0], 0)[whole]
            out.append(
                {
                    "batch_spread": _mean_finite(self._spread[:m, s]),
                    "batch_logdet": _mean_finite(self._logdet[:m, s]),
                    "reuse_top1": top_share(held),
                    "reuse_gini": gini(held),
                    "start_cells": float(np.unique(self._keys[:u, s]).shape[0]) if self.cells else None,
                    "inclusion_cv": coefficient_of_variation(totals),
                    "never_drawn": float((counts == 0).mean()) if counts.size else None,
                    **{k: v[s] for k, v in selection.items()},
                }
            )
        self.draws[:, : int(st.size.max()), 0] = 0  # slots past every buffer's size were never drawn
        self._start_size = st.size.copy()
        self._start_gen = st.meta[:, :, GENERATION].copy()
        self._epoch_updates = 0
        self._measured = 0
        return out

    def _selection_epoch(self, stats: dict) -> dict[str, list[float | None]]:
        """per_dpp's ``first_pick_lowest`` and ``keep_centroid_corr`` per seed over the epoch (None for other rules)."""
        groups = self.storage.num_groups
        if "selection_calls" not in stats:
            return {"first_pick_lowest": [None] * groups, "keep_centroid_corr": [None] * groups}
        now = {
            k: np.asarray(stats[k], dtype=np.float64)
            for k in ("selection_calls", "first_pick_lowest", "keep_centroid_sums")
        }
        last = self._selection_last or {k: np.zeros_like(v) for k, v in now.items()}
        self._selection_last = {k: v.copy() for k, v in now.items()}
        calls = now["selection_calls"] - last["selection_calls"]
        lowest = now["first_pick_lowest"] - last["first_pick_lowest"]
        sums = now["keep_centroid_sums"] - last["keep_centroid_sums"]
        return {
            "first_pick_lowest": [float(lowest[s] / calls[s]) if calls[s] > 0 else None for s in range(groups)],
            "keep_centroid_corr": [keep_correlation(sums[s]) for s in range(groups)],
        }
