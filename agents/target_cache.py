"""Target-network Q-values of stored transitions, kept between target copies.

The target net changes only when the online net is copied into it (every
``agent.target_period`` updates), so ``Q_target(s')`` of a stored transition is the
same for every candidate pass until then, or until its slot is overwritten. A
``TargetCache`` holds, per seed and replay slot, the value and the (slot generation,
target version) it was computed for; a candidate pass computes the target net only on
the slots it misses and reads the rest.

This changes no result: a row of a forward pass (``agents.mlp``) depends only on its own
input row and the weights, not on the other rows or on how many there are, so a value
computed in one pass equals the value a full pass would give, bit for bit.

Memory: per seed and slot up to the highest slot drawn, the A float32 values and two
int64 stamps (48 bytes with the maze's 8 actions).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _plan(indices, generations, stamp_gen, stamp_ver, version, miss_k, n_miss):  # pragma: no cover - numba
    """Per seed, the candidate positions ``k`` whose slot has no value for this target version: ``miss_k[s, :n]``.

    A slot met twice is listed once: it is stamped on the first meeting (its value is
    written by :func:`_store` before anything reads it). Returns the largest miss count.
    """
    n_seeds, k = indices.shape
    most = 0
    for s in range(n_seeds):
        n = 0
        for j in range(k):
            slot = indices[s, j]
            g = generations[s, j]
            if stamp_gen[s, slot] != g or stamp_ver[s, slot] != version:
                stamp_gen[s, slot] = g
                stamp_ver[s, slot] = version
                miss_k[s, n] = j
                n += 1
        n_miss[s] = n
        most = max(most, n)
    return most


@njit(cache=True)
def _rows(next_obs, miss_k, n_miss, out):  # pragma: no cover - numba
    """``out[s, i] = next_obs[s, miss_k[s, i]]`` for the misses, then copies of the first row as padding."""
    n_seeds, rows, d = out.shape
    for s in range(n_seeds):
        n = n_miss[s]
        for i in range(rows):
            j = miss_k[s, i] if i < n else (miss_k[s, 0] if n > 0 else 0)
            src, dst = next_obs[s, j], out[s, i]  # 1-D views: loops over their range vectorise
            for c in range(d):
                dst[c] = src[c]


@njit(cache=True)
def _store(q_new, indices, miss_k, n_miss, values):  # pragma: no cover - numba
    """``values[s, slot] = q_new[s, i]`` for miss ``i`` of seed ``s`` (slot ``indices[s, miss_k[s, i]]``)."""
    a = q_new.shape[2]
    for s in range(q_new.shape[0]):
        for i in range(n_miss[s]):
            src, dst = q_new[s, i], values[s, indices[s, miss_k[s, i]]]
            for c in range(a):
                dst[c] = src[c]


@njit(cache=True)
def _read(values, indices, out):  # pragma: no cover - numba
    """``out[s, j] = values[s, indices[s, j]]``."""
    a = out.shape[2]
    for s in range(indices.shape[0]):
        for j in range(indices.shape[1]):
            src, dst = values[s, indices[s, j]], out[s, j]
            for c in range(a):
                dst[c] = src[c]


class TargetCache:
    """Per seed and slot: ``Q_target(s')`` and the (generation, target version) it holds; grown on demand."""

    def __init__(self, num_seeds: int, n_actions: int) -> None:
        self.num_seeds, self.n_actions = num_seeds, n_actions
        self.version = 0  # bumped by the learner at every target copy
        self._alloc(0)

    def _alloc(self, slots: int) -> None:
        self.values = np.zeros((self.num_seeds, slots, self.n_actions), np.float32)
        self.stamp_gen = np.full((self.num_seeds, slots), -1, np.int64)
        self.stamp_ver = np.full((self.num_seeds, slots), -1, np.int64)

    def _fit(self, top: int) -> None:
        """Room for slots ``0..top`` (doubling; the held values move over)."""
        have = self.values.shape[1]
        if top < have:
            return
        old = (self.values, self.stamp_gen, self.stamp_ver)
        self._alloc(max(top + 1, 2 * have, 1024))
        self.values[:, :have], self.stamp_gen[:, :have], self.stamp_ver[:, :have] = old

    def misses(
        self, indices: np.ndarray, generations: np.ndarray, next_obs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Plan a pass over candidates ``indices``/``generations`` int64 ``[S, K]`` with ``next_obs`` float32
        ``[S, K, D]``.

        Returns ``(miss_k, n_miss, rows)``: the missed positions per seed, their counts, and
        the next observations to put through the target net, ``[S, R, D]`` with R the
        largest count (None when nothing is missed); a seed with fewer misses is padded
        with copies of a row, whose values are not stored.
        The missed slots are stamped as held: :meth:`store` must follow.
        """
        self._fit(int(indices.max()))
        s, k = indices.shape
        miss_k = np.empty((s, k), np.int64)
        n_miss = np.empty(s, np.int64)
        most = _plan(indices, generations, self.stamp_gen, self.stamp_ver, self.version, miss_k, n_miss)
        if most == 0:
            return miss_k, n_miss, None
        rows = np.empty((s, most, next_obs.shape[2]), np.float32)
        _rows(next_obs, miss_k, n_miss, rows)
        return miss_k, n_miss, rows

    def store(self, q_new: np.ndarray, indices: np.ndarray, miss_k: np.ndarray, n_miss: np.ndarray) -> None:
        """Write the target net's values ``q_new [S, R, A]`` of the planned misses."""
        _store(q_new, indices, miss_k, n_miss, self.values)

    def read(self, indices: np.ndarray) -> np.ndarray:
        """float32 ``[S, K, A]``: the held values of ``indices`` (all held after :meth:`store`)."""
        out = np.empty(indices.shape + (self.n_actions,), np.float32)
        _read(self.values, indices, out)
        return out
