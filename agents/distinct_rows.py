"""The distinct rows of a grouped batch of network inputs, for passes whose rows are independent.

A candidate batch of K prioritised draws repeats observations: a maze has a few hundred
states and the draws favour some of them, so 128 candidates of one seed often hold only
25-40 distinct observations. A network's output for one input row depends on that row
alone (``agents.mlp`` computes every row the same way whatever the row count), so the
online net's candidate pass can run on the distinct observations and be read back per
candidate.

:func:`distinct_rows` groups the rows of ``x [S, K, D]`` that are equal bit for bit (a hash
table per seed, every hit confirmed word for word), and returns them as ``[S, M, D]`` with
``M`` the largest per-seed count rounded up to a multiple of ``block`` rows (a seed's
unused rows are copies of its first row), plus ``where [S, K]``: the position of each input
row among its seed's distinct rows. Bitwise-equal rows give bitwise-equal outputs, so
reading the outputs back through ``where`` gives every row's own value.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_FNV_OFFSET = np.uint64(0xCBF29CE484222325)
_FNV_PRIME = np.uint64(0x100000001B3)


@njit(cache=True)
def _table_bits(k):  # pragma: no cover - numba
    """log2 of a hash table with at least ``2 k`` entries."""
    bits = 1
    while (1 << bits) < 2 * k:
        bits += 1
    return bits


@njit(cache=True)
def distinct_rows(x, block):  # pragma: no cover - numba
    """``(rows, where)`` for float32 ``x`` [S, K, D] (C order): see the module docstring. O(S K D).

    ``rows`` float32 [S, M, D], the distinct rows of each seed in order of first
    occurrence; ``where`` int64 [S, K] with ``rows[s, where[s, j]]`` equal to ``x[s, j]``
    bit for bit. ``M`` is a multiple of ``block`` (at least ``block``).
    """
    n_seeds, k, d = x.shape
    bits = x.view(np.uint32) if x.flags.c_contiguous else np.ascontiguousarray(x).view(np.uint32)
    size = 1 << _table_bits(k)
    mask = np.uint64(size - 1)
    table = np.empty(size, np.int64)
    first = np.empty((n_seeds, k), np.int64)  # the first input row of each distinct row
    count = np.empty(n_seeds, np.int64)
    where = np.empty((n_seeds, k), np.int64)
    hashes = np.empty(k, np.uint64)
    most = 0
    for s in range(n_seeds):
        table[:] = -1
        u = 0
        for j in range(k):
            row = bits[s, j]
            h = _FNV_OFFSET
            for c in range(d):
                h = (h ^ np.uint64(row[c])) * _FNV_PRIME
            hashes[j] = h
            pos = (h ^ (h >> np.uint64(29))) & mask
            while True:
                g = table[pos]
                if g < 0:
                    table[pos] = u
                    first[s, u] = j
                    where[s, j] = u
                    u += 1
                    break
                r = first[s, g]
                same = hashes[r] == h
                if same:
                    other = bits[s, r]
                    for c in range(d):
                        if other[c] != row[c]:
                            same = False
                            break
                if same:
                    where[s, j] = g
                    break
                pos = (pos + np.uint64(1)) & mask
        count[s] = u
        most = max(most, u)
    m = max(block, -(-most // block) * block)
    rows = np.empty((n_seeds, m, d), np.float32)
    for s in range(n_seeds):
        for i in range(m):
            src = x[s, first[s, i] if i < count[s] else first[s, 0]]
            dst = rows[s, i]
            for c in range(d):
                dst[c] = src[c]
    return rows, where
