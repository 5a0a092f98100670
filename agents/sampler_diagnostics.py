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

Cost: the diversity kernel is O(B^2 F + B^3) per seed; it runs on every
``diversity_every``-th update of the run (the first included). The reuse counts
and the cells are taken at every update. Before the first update every key is None.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from perdpp.envs.multi.observation import ID_START
from perdpp.samplers.batch import Batch
from perdpp.samplers.greedy_map import median_pairwise_distance_t
from perdpp.samplers.storage import ACTION, GENERATION, RingStorage

KEYS = ("batch_spread", "batch_logdet", "reuse_top1", "reuse_gini", "start_cells")

#: Added to the kernel's diagonal before the log-determinant (see the module docstring).
LOGDET_JITTER = 1e-6

#: The diversity kernel runs on every k-th update: per update it cost about as much as the
#: rest of the diagnostics together, and every 4th keeps the epoch mean on >= 100 batches.
DIVERSITY_EVERY = 4

#: The most-drawn share of held transitions whose draws ``reuse_top1`` reports.
TOP_SHARE = 0.01


def reference_scale(rec: np.ndarray, meta: np.ndarray, d: int, n: int,
                    n_actions: int) -> tuple[np.ndarray, np.ndarray, float]:
    """``(mean, scale, bandwidth)`` of the reference kernel from one buffer's first ``n`` slots.

    ``rec`` float32 [C, W], ``meta`` int64 [C, 4] of one group (``RingStorage`` layout).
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
def batch_diversity(obs, next_obs, rewards, actions, mean, scale, bandwidth, jitter, spread,
                    logdet):  # pragma: no cover - numba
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
    x = np.empty((b, f), dtype=np.float64)
    lk = np.empty((b, b), dtype=np.float64)
    pairs = b * (b - 1) / 2.0
    for s in range(num_groups):
        g = -1.0 / (2.0 * bandwidth[s] * bandwidth[s])
        mu = mean[s]
        sc = scale[s]
        for i in range(b):
            for c in range(d):
                x[i, c] = (obs[s, i, c] - mu[c]) * sc[c]
                x[i, d + c] = (next_obs[s, i, c] - mu[d + c]) * sc[d + c]
            x[i, 2 * d] = (rewards[s, i] - mu[2 * d]) * sc[2 * d]
            a = actions[s, i]
            for c in range(n_act):
                hot = 1.0 if a == c else 0.0
                x[i, 2 * d + 1 + c] = (hot - mu[2 * d + 1 + c]) * sc[2 * d + 1 + c]
        total = 0.0
        for i in range(b):
            lk[i, i] = 1.0 + jitter
            for j in range(i):
                sq = 0.0
                for c in range(f):
                    u = x[i, c] - x[j, c]
                    sq += u * u
                total += np.sqrt(sq)
                lk[i, j] = np.exp(g * sq)
        spread[s] = total / pairs
        # Cholesky, lower triangle in place: log det = 2 sum log diag.
        ld = 0.0
        for j in range(b):
            v = lk[j, j]
            for k in range(j):
                v -= lk[j, k] * lk[j, k]
            if not v > 0.0:
                ld = np.nan
                break
            dj = np.sqrt(v)
            lk[j, j] = dj
            ld += 2.0 * np.log(dj)
            inv = 1.0 / dj
            for i in range(j + 1, b):
                w = lk[i, j]
                for k in range(j):
                    w -= lk[i, k] * lk[j, k]
                lk[i, j] = w * inv
        logdet[s] = ld


@njit(cache=True)
def count_draws(indices, generations, counts, gens):  # pragma: no cover - numba
    """Add one draw per entry of ``indices`` [S, B] to ``counts`` [S, C] (int64).

    ``gens`` [S, C] holds the generation each count belongs to; a draw of a slot
    written since restarts its count (it is another transition). O(S B).
    """
    num_groups, b = indices.shape
    for s in range(num_groups):
        for k in range(b):
            slot = indices[s, k]
            if gens[s, slot] != generations[s, k]:
                gens[s, slot] = generations[s, k]
                counts[s, slot] = 0
            counts[s, slot] += 1


def gini(counts: np.ndarray) -> float | None:
    """Gini coefficient of non-negative ``counts`` [N]; None when N = 0 or every count is 0."""
    n = counts.shape[0]
    total = float(counts.sum())
    if n == 0 or total <= 0.0:
        return None
    x = np.sort(counts.astype(np.float64))
    ranks = np.arange(1, n + 1, dtype=np.float64)
    return float(2.0 * np.dot(ranks, x) / (n * total) - (n + 1.0) / n)


def top_share(counts: np.ndarray, share: float = TOP_SHARE) -> float | None:
    """Share of ``sum(counts)`` held by the ``ceil(share * N)`` (>= 1) largest counts; None if nothing was drawn."""
    n = counts.shape[0]
    total = float(counts.sum())
    if n == 0 or total <= 0.0:
        return None
    top = max(1, math.ceil(share * n))
    return float(np.partition(counts, n - top)[n - top:].sum() / total)


def cell_keys(obs: np.ndarray) -> np.ndarray:
    """uint64 [...]: one key per observation (``[..., D]`` float32) naming its start cell (and agent).

    The float32 bits of the goal offset (columns 0, 1) side by side: equal keys
    are equal offsets, exactly. (A multi-agent observation's agent identity is
    kept apart and folded in by :func:`distinct_cells`.)
    """
    bits = np.ascontiguousarray(obs[..., :2]).view(np.uint32)
    return (bits[..., 0].astype(np.uint64) << np.uint64(32)) | bits[..., 1].astype(np.uint64)


def distinct_cells(keys: np.ndarray, agents: np.ndarray | None) -> int:
    """Number of distinct keys [N] (distinct (agent, key) pairs when ``agents`` [N] is given)."""
    if agents is None:
        return int(np.unique(keys).shape[0])
    return int(sum(np.unique(keys[agents == a]).shape[0] for a in np.unique(agents)))


class SamplerDiagnostics:
    """Per-seed accumulators of one run's epoch: :meth:`observe` every update, :meth:`close_epoch` per epoch."""

    def __init__(self, storage: RingStorage, num_actions: int | None, diversity_every: int = DIVERSITY_EVERY) -> None:
        if diversity_every < 1:
            raise ValueError(f"diversity_every must be >= 1, got {diversity_every}")
        self.storage = storage
        self.num_actions = num_actions
        self.diversity_every = int(diversity_every)
        s, c = storage.num_groups, storage.capacity
        self.counts = np.zeros((s, c), dtype=np.int64)
        self.gens = np.full((s, c), -1, dtype=np.int64)
        self.reference: list[tuple[np.ndarray, np.ndarray, float]] | None = None
        self.updates = 0  # over the run: which updates the diversity kernel measures
        self._spread = np.zeros(s)
        self._logdet = np.zeros(s)
        self._measured = np.zeros(s, dtype=np.int64)  # batches with a finite log-determinant, per seed
        self._logdet_n = np.zeros(s, dtype=np.int64)
        self._keys: list[np.ndarray] = []
        self._agents: list[np.ndarray] = []
        self._epoch_updates = 0
        self._out_spread = np.empty(s)
        self._out_logdet = np.empty(s)

    def _build_reference(self) -> None:
        st = self.storage
        d = st.obs_dim
        sizes = st.size
        n_act = self.num_actions
        if n_act is None:  # a buffer that takes any action: the ones held at the first update
            n_act = int(max(st.meta[s, : sizes[s], ACTION].max() for s in range(st.num_groups))) + 1
        self.reference = [reference_scale(st.rec[s], st.meta[s], d, int(sizes[s]), n_act)
                          for s in range(st.num_groups)]
        self._mean = np.stack([r[0] for r in self.reference])
        self._scale = np.stack([r[1] for r in self.reference])
        self._bandwidth = np.array([r[2] for r in self.reference])

    def observe(self, batch: Batch) -> None:
        """Account for one update's grouped minibatch ``[S, B, ...]`` (read only)."""
        if self.reference is None:
            self._build_reference()
        count_draws(batch.indices, batch.generations, self.counts, self.gens)
        self._keys.append(cell_keys(batch.obs))
        if batch.obs.shape[-1] > ID_START:
            self._agents.append(np.argmax(batch.obs[..., ID_START:], axis=-1))
        b = batch.indices.shape[1]
        if self.updates % self.diversity_every == 0 and b >= 2:
            self._diversity(batch)
        self.updates += 1
        self._epoch_updates += 1

    def _diversity(self, batch: Batch) -> None:
        batch_diversity(batch.obs, batch.next_obs, batch.rewards, batch.actions, self._mean, self._scale,
                        self._bandwidth, LOGDET_JITTER, self._out_spread, self._out_logdet)
        self._spread += self._out_spread
        self._measured += 1
        ok = np.isfinite(self._out_logdet)
        self._logdet[ok] += self._out_logdet[ok]
        self._logdet_n += ok

    def close_epoch(self) -> list[dict[str, float | None]]:
        """One dict per seed with :data:`KEYS` for the epoch's updates; resets the epoch's accumulators."""
        st = self.storage
        num = st.num_groups
        out: list[dict[str, float | None]] = []
        keys = np.stack(self._keys, axis=1) if self._keys else None  # [S, U, B]
        agents = np.stack(self._agents, axis=1) if self._agents else None
        for s in range(num):
            if self._epoch_updates == 0:
                out.append(dict.fromkeys(KEYS))
                continue
            n = int(st.size[s])
            held = self.counts[s, :n] * (self.gens[s, :n] == st.meta[s, :n, GENERATION])
            assert keys is not None
            out.append({
                "batch_spread": float(self._spread[s] / self._measured[s]) if self._measured[s] else None,
                "batch_logdet": float(self._logdet[s] / self._logdet_n[s]) if self._logdet_n[s] else None,
                "reuse_top1": top_share(held),
                "reuse_gini": gini(held),
                "start_cells": float(distinct_cells(keys[s].reshape(-1),
                                                    None if agents is None else agents[s].reshape(-1))),
            })
        self.counts[:] = 0
        self._spread[:] = 0.0
        self._logdet[:] = 0.0
        self._measured[:] = 0
        self._logdet_n[:] = 0
        self._keys.clear()
        self._agents.clear()
        self._epoch_updates = 0
        return out
