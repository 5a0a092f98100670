"""Transition features for the DPP kernel.

A transition ``(s, a, r, s')`` becomes the column ``[s, s', r, onehot(a)]``
(length ``2 D + 1 + A``, ``A`` = number of distinct actions among the
candidates). Every feature is then standardised with the candidate batch's
own mean and standard deviation, so that one kernel bandwidth (the median
heuristic) fits every environment without tuning and no raw scale (rewards
of +-500 next to grid offsets of a few cells) swamps the others. A feature
that is constant over the batch (std = 0) carries no diversity information
and is set to 0 rather than divided by zero. The one-hot columns are
standardised like the rest, so two transitions that differ only in a rare
action end up further apart than two that differ in a common one: rarity
counts as diversity. Output is transposed, ``[F, K]``, the layout
:func:`samplers.greedy_map.greedy_map_t` reads.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from perdpp.samplers.storage import ACTION


@njit(cache=True)
def _action_codes(actions):
    """Map actions int64 [K] to dense codes ``0..A-1``; returns ``(codes, A)``.

    A direct offset when the action range is < K (the usual case, O(K)),
    else through the sorted distinct values (O(K log K)).
    """
    k = actions.shape[0]
    lo = actions[0]
    hi = actions[0]
    for j in range(k):
        lo = min(lo, actions[j])
        hi = max(hi, actions[j])
    codes = np.empty(k, dtype=np.int64)
    if hi - lo < k:
        for j in range(k):
            codes[j] = actions[j] - lo
        return codes, hi - lo + 1
    values = np.unique(actions)
    for j in range(k):
        codes[j] = np.searchsorted(values, actions[j])
    return codes, values.shape[0]


@njit(cache=True)
def _finish_row(xt, r, total, sq_total, k):  # pragma: no cover - numba
    """Row ``r`` of ``xt`` to zero mean, unit std given its sum and, about the mean, its sum of squares."""
    mean = total / k
    std = np.sqrt(sq_total / k)
    # Relative guard: a row constant up to float32 storage noise is constant.
    if std <= 1e-12 * max(1.0, abs(mean)):
        for j in range(k):
            xt[r, j] = 0.0
    else:
        inv = 1.0 / std
        for j in range(k):
            xt[r, j] = (xt[r, j] - mean) * inv


@njit(cache=True)
def _sum_rows(xt, r, total):  # pragma: no cover - numba
    """``total[r + i]`` = the left-to-right sum of row ``r + i`` of ``xt``, i < 4 (four chains at once)."""
    a0 = a1 = a2 = a3 = 0.0
    x0, x1, x2, x3 = xt[r], xt[r + 1], xt[r + 2], xt[r + 3]
    for j in range(xt.shape[1]):
        a0 += x0[j]
        a1 += x1[j]
        a2 += x2[j]
        a3 += x3[j]
    total[r], total[r + 1], total[r + 2], total[r + 3] = a0, a1, a2, a3


@njit(cache=True)
def _sum_sq_rows(xt, r, mean, out):  # pragma: no cover - numba
    """``out[r + i]`` = the left-to-right sum of ``(x - mean[r + i])^2`` over row ``r + i``, i < 4."""
    a0 = a1 = a2 = a3 = 0.0
    m0, m1, m2, m3 = mean[r], mean[r + 1], mean[r + 2], mean[r + 3]
    x0, x1, x2, x3 = xt[r], xt[r + 1], xt[r + 2], xt[r + 3]
    for j in range(xt.shape[1]):
        d0 = x0[j] - m0
        d1 = x1[j] - m1
        d2 = x2[j] - m2
        d3 = x3[j] - m3
        a0 += d0 * d0
        a1 += d1 * d1
        a2 += d2 * d2
        a3 += d3 * d3
    out[r], out[r + 1], out[r + 2], out[r + 3] = a0, a1, a2, a3


@njit(cache=True)
def standardise_rows(xt):
    """In place: each row of ``xt`` [F, K] to zero mean, unit std (std 0 -> row of zeros). O(F K).

    Each row's mean and variance are left-to-right sums over its K entries (the order
    fixes the rounding); four rows are summed at once, so four independent addition
    chains are in flight instead of one.
    """
    f, k = xt.shape
    total = np.empty(f)
    for r in range(0, f - f % 4, 4):
        _sum_rows(xt, r, total)
    for r in range(f - f % 4, f):
        acc = 0.0
        for j in range(k):
            acc += xt[r, j]
        total[r] = acc
    mean = np.empty(f)
    for r in range(f):
        mean[r] = total[r] / k
    sq = np.empty(f)
    for r in range(0, f - f % 4, 4):
        _sum_sq_rows(xt, r, mean, sq)
    for r in range(f - f % 4, f):
        acc = 0.0
        m = mean[r]
        for j in range(k):
            dv = xt[r, j] - m
            acc += dv * dv
        sq[r] = acc
    for r in range(f):
        _finish_row(xt, r, total[r], sq[r], k)


def _standardise_rows_reference(xt: np.ndarray) -> None:
    """One row at a time, as :func:`standardise_rows` defines it (the test reference)."""
    f, k = xt.shape
    for r in range(f):
        mean = 0.0
        for j in range(k):
            mean += float(xt[r, j])
        mean /= k
        var = 0.0
        for j in range(k):
            dv = float(xt[r, j]) - mean
            var += dv * dv
        std = np.sqrt(var / k)
        if std <= 1e-12 * max(1.0, abs(mean)):
            xt[r, :] = 0.0
        else:
            inv = 1.0 / std
            xt[r, :] = (xt[r, :] - mean) * inv


@njit(cache=True)
def _fill_onehot(xt, base, codes):
    """``xt[base + codes[j], j] = 1`` for every candidate j. O(K)."""
    for j in range(codes.shape[0]):
        xt[base + codes[j], j] = 1.0


@njit(cache=True)
def slot_features_t(obs_rec, rec, reward_col, meta, d, s, indices):
    """Standardised features ``[2D + 1 + A, K]`` float64 of slots ``indices`` [K] of group ``s``.

    Reads the ring storage directly (no intermediate Batch): ``obs_rec``, ``rec``,
    ``reward_col`` and ``meta`` of a :class:`~samplers.storage.RingStorage` of either
    layout (a bool layout's 0/1 bytes give the features float32 0/1 would). O(K (D + A)).
    """
    k = indices.shape[0]
    actions = np.empty(k, dtype=np.int64)
    for j in range(k):
        actions[j] = meta[s, indices[j], ACTION]
    codes, n_act = _action_codes(actions)
    xt = np.zeros((2 * d + 1 + n_act, k), dtype=np.float64)
    for j in range(k):
        slot = indices[j]
        row = obs_rec[s, slot]
        for c in range(2 * d):
            xt[c, j] = row[c]
        xt[2 * d, j] = rec[s, slot, reward_col]
    _fill_onehot(xt, 2 * d + 1, codes)
    standardise_rows(xt)
    return xt


@njit(cache=True)
def storage_features_t(rec, meta, d, s, indices):
    """:func:`slot_features_t` of a float32 layout's ``rec`` (reward in column ``2D``)."""
    return slot_features_t(rec, rec, 2 * d, meta, d, s, indices)


@njit(cache=True)
def batch_features_t(obs, next_obs, rewards, actions, s, positions):
    """:func:`storage_features_t` of the rows ``positions`` [K] of group ``s`` of a gathered batch.

    ``obs``/``next_obs`` float32 [S, B, D], ``rewards`` float32 [S, B], ``actions`` int64
    [S, B]: the exact copies of the storage fields that a draw gathered, so the features
    are the same bit for bit; read from the batch, which the draw has just written
    (in cache), rather than from scattered ring slots. O(K (D + A)).
    """
    k = positions.shape[0]
    d = obs.shape[2]
    acts = np.empty(k, dtype=np.int64)
    for j in range(k):
        acts[j] = actions[s, positions[j]]
    codes, n_act = _action_codes(acts)
    xt = np.zeros((2 * d + 1 + n_act, k), dtype=np.float64)
    for j in range(k):
        p = positions[j]
        for c in range(d):
            xt[c, j] = obs[s, p, c]
        for c in range(d):
            xt[d + c, j] = next_obs[s, p, c]
        xt[2 * d, j] = rewards[s, p]
    _fill_onehot(xt, 2 * d + 1, codes)
    standardise_rows(xt)
    return xt


@njit(cache=True)
def _arrays_features_t(obs, actions, rewards, next_obs):
    """As :func:`storage_features_t`, from arrays: float64 [K, D] x2, int64 [K], float64 [K]."""
    k, d = obs.shape
    codes, n_act = _action_codes(actions)
    xt = np.zeros((2 * d + 1 + n_act, k), dtype=np.float64)
    for j in range(k):
        for c in range(d):
            xt[c, j] = obs[j, c]
            xt[d + c, j] = next_obs[j, c]
        xt[2 * d, j] = rewards[j]
    _fill_onehot(xt, 2 * d + 1, codes)
    standardise_rows(xt)
    return xt


def transition_features(obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
    """Standardised DPP features float64 [K, 2D + 1 + A] of K transitions.

    ``obs``/``next_obs`` [K, *obs_shape] (flattened), ``actions`` int [K],
    ``rewards`` [K]. Columns: obs, next_obs, reward, one-hot action; see the
    module docstring for the standardisation.
    """
    k = np.shape(actions)[0]
    o = np.ascontiguousarray(obs, dtype=np.float64).reshape(k, -1)
    n = np.ascontiguousarray(next_obs, dtype=np.float64).reshape(k, -1)
    if k < 1:
        raise ValueError("need at least one transition")
    xt = _arrays_features_t(
        o, np.ascontiguousarray(actions, dtype=np.int64), np.ascontiguousarray(rewards, dtype=np.float64), n
    )
    return np.ascontiguousarray(xt.T)
