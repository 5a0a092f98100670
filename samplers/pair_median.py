"""The median pairwise distance of candidates with repeated feature columns, over their distinct columns.

A PER candidate batch repeats transitions: distinct slots often hold the same
``(s, a, r, s')`` (a deterministic maze has a few hundred distinct transitions), so of
the ``K (K - 1) / 2`` pair distances that the median bandwidth heuristic ranks, many
are copies. :func:`median_pairwise_distance_dedup` computes each distinct pair once:

- columns of ``xt`` [F, K] that are equal bit for bit form a group (found with a hash
  table and confirmed column against column); group ``a`` has ``w_a`` members;
- the distances between groups are computed by the all-pairs kernel of
  ``samplers.greedy_map`` on one representative column each. A pair's squared
  distance adds the same squared differences in the same feature order whichever way
  round the pair is taken (``(x - y)^2 == (y - x)^2`` in IEEE arithmetic), so every
  value equals the one the full computation gives for any pair of members;
- pair ``(a, b)`` stands for ``w_a w_b`` pairs and a group for ``w_a (w_a - 1) / 2``
  zero distances; the middle order statistics of the positive distances are selected
  on these multiplicities (a weighted radix selection, as
  ``greedy_map._select_positive_pair`` without weights).

The result equals :func:`samplers.greedy_map.median_pairwise_distance_t` bit for bit
(tested against it). Columns with a non-finite entry, ``K > 128`` (sampled pairs) and
batches with few repeats go the full way.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from perdpp.samplers.greedy_map import (
    _EXACT_PAIRS_MAX_K,
    _SELECT_SMALL,
    _all_pair_sq_dists,
    median_pairwise_distance_into,
    radix_bins,
    rank_bin,
)

_TABLE_BITS = 8  # hash table of 256 entries for up to 128 columns
_EXPONENT = np.int64(0x7FF0000000000000)
#: Distinct pairs below this share of all pairs take the grouped way (both ways give the same value).
GROUPED_BELOW = 0.85


@njit(cache=True)
def column_groups(xt, rep, weight, group):  # pragma: no cover - numba
    """Groups of bitwise-equal columns of ``xt`` [F, K] float64; returns their count U, or -1 if an entry is not finite.

    Writes ``rep[:U]`` (the first column of each group, ascending), ``weight[:U]`` (its
    members) and ``group[:K]`` (the group of each column; not written when -1 is
    returned). ``K <= 2**_TABLE_BITS / 2``. O(F K).
    """
    f, k = xt.shape
    bits = xt.view(np.int64) if xt.flags.c_contiguous else np.ascontiguousarray(xt).view(np.int64)
    h = np.empty(k, np.uint64)
    for j in range(k):
        h[j] = np.uint64(0xCBF29CE484222325)
    bad = False
    for c in range(f):
        row = bits[c]
        for j in range(k):
            x = row[j]
            bad |= (x & _EXPONENT) == _EXPONENT
            h[j] = (h[j] ^ np.uint64(x)) * np.uint64(0x100000001B3)
    if bad:
        return -1
    size = 1 << _TABLE_BITS
    mask = np.uint64(size - 1)
    table = np.full(size, -1, np.int64)  # group id per entry
    u = 0
    for j in range(k):
        hj = h[j]
        pos = (hj ^ (hj >> np.uint64(29))) & mask
        while True:
            g = table[pos]
            if g < 0:
                table[pos] = u
                rep[u] = j
                weight[u] = 1
                group[j] = u
                u += 1
                break
            r = rep[g]
            same = h[r] == hj
            if same:
                for c in range(f):
                    if bits[c, r] != bits[c, j]:
                        same = False
                        break
            if same:
                weight[g] += 1
                group[j] = g
                break
            pos = (pos + np.uint64(1)) & mask
    return u


@njit(cache=True)
def _select_weighted_pair(v, w, n, rank, zeros, keys, kw, hist, lo, hi):  # pragma: no cover - numba
    """The ``rank``-th and ``rank + 1``-th smallest (0-based) positive values of the multiset where ``v[i]`` occurs
    ``w[i]`` times.

    ``v`` float64 [n] finite and >= 0, ``w`` int64 [n] >= 1, both only read; ``zeros``: the
    total weight of the entries equal to 0 (skipped); ``lo``/``hi``: the smallest and
    largest bit patterns (int64) of the positive entries. The second value is inf if
    ``rank + 1`` is not below the positive weight. Radix levels of ``greedy_map._RADIX_BITS`` bits below
    the candidates' common prefix, as ``greedy_map._select_positive_pair`` with the counts
    weighted: the first level reads ``v``, the bin holding the rank is compacted into
    ``keys``/``kw`` (int64 [n]) and refined there. ``hist`` int64 [RADIX_HIST_SIZE] scratch.
    """
    src = v[:n].view(np.int64)
    srcw = w
    cnt = n
    skip = zeros
    nxt = np.int64(0x7FF0000000000000)
    stepped = False
    while lo != hi:
        if cnt <= _SELECT_SMALL:
            m = 0
            for i in range(cnt):  # the candidates (at least lo), insertion sorted by key with their weights
                x = src[i]
                if x >= lo:
                    y = srcw[i]
                    j = m
                    while j > 0 and keys[j - 1] > x:
                        keys[j] = keys[j - 1]
                        kw[j] = kw[j - 1]
                        j -= 1
                    keys[j] = x
                    kw[j] = y
                    m += 1
            i, below = rank_bin(kw, rank)
            a = keys[i]
            if rank + 1 < below + kw[i]:
                nxt = a
            elif i + 1 < m:
                nxt = keys[i + 1]
            return np.array([a]).view(np.float64)[0], np.array([nxt]).view(np.float64)[0]
        shift, nbins = radix_bins(lo, hi)
        # Repeated distances put runs of entries into one bin: four interleaved histograms keep
        # the increments independent when there are many entries per bin.
        ways = 4 if cnt >= 4 * nbins else 1
        for b in range(ways * nbins):
            hist[b] = 0
        i = 0
        if ways == 4:
            while i + 4 <= cnt:
                x0 = src[i]
                x1 = src[i + 1]
                x2 = src[i + 2]
                x3 = src[i + 3]
                hist[((x0 if x0 > lo else lo) - lo) >> shift] += srcw[i]
                hist[nbins + (((x1 if x1 > lo else lo) - lo) >> shift)] += srcw[i + 1]
                hist[2 * nbins + (((x2 if x2 > lo else lo) - lo) >> shift)] += srcw[i + 2]
                hist[3 * nbins + (((x3 if x3 > lo else lo) - lo) >> shift)] += srcw[i + 3]
                i += 4
            for b in range(nbins):
                hist[b] += (hist[nbins + b] + hist[2 * nbins + b]) + hist[3 * nbins + b]
        while i < cnt:
            x0 = src[i]
            hist[((x0 if x0 > lo else lo) - lo) >> shift] += srcw[i]
            i += 1
        hist[0] -= skip
        b, below = rank_bin(hist, rank)
        rank -= below
        last = not stepped and rank + 1 == hist[b]
        base = lo
        new_lo = hi
        new_hi = lo
        m = 0
        if last:  # also the smallest entry above the bin; a loop of its own keeps the usual one lean
            stepped = True
            for i in range(cnt):
                x = src[i]
                key = (x - base) >> shift  # negative for the skipped zeros
                if key == b:
                    keys[m] = x
                    kw[m] = srcw[i]
                    m += 1
                    new_lo = x if x < new_lo else new_lo
                    new_hi = x if x > new_hi else new_hi
                elif key > b and x < nxt:
                    nxt = x
        else:
            for i in range(cnt):
                x = src[i]
                if ((x - base) >> shift) == b:
                    keys[m] = x
                    kw[m] = srcw[i]
                    m += 1
                    new_lo = x if x < new_lo else new_lo
                    new_hi = x if x > new_hi else new_hi
        src = keys
        srcw = kw
        cnt = m
        skip = 0
        lo = new_lo
        hi = new_hi
    total = 0
    for i in range(cnt):
        total += srcw[i] if src[i] >= lo else 0
    total -= skip
    if not stepped and rank + 1 < total:
        nxt = lo
    return np.array([lo]).view(np.float64)[0], np.array([nxt]).view(np.float64)[0]


@njit(cache=True)
def representatives(xt, u, rep):  # pragma: no cover - numba
    """The first column of each of the U groups of ``xt`` [F, K] (``rep`` of :func:`column_groups`): [F, U]."""
    f = xt.shape[0]
    xu = np.empty((f, u), np.float64)
    for c in range(f):
        for a in range(u):
            xu[c, a] = xt[c, rep[a]]
    return xu


@njit(cache=True)
def _grouped_median(xu, k, weight, sq, pw, keys, kw, hist):  # pragma: no cover - numba
    """The median over the U groups' representatives ``xu`` [F, U] with multiplicities (K columns in all); see the
    module docstring."""
    u = xu.shape[1]
    n = u * (u - 1) // 2
    _all_pair_sq_dists(xu, sq[:n])
    zeros = 0
    p = 0
    for a in range(u - 1):  # pair weights, i-major as the distances
        wa = weight[a]
        zeros += wa * (wa - 1) // 2
        m = u - 1 - a
        seg = pw[p : p + m]  # 1-D views and a loop over their range: vectorised
        later = weight[a + 1 : u]
        for t in range(m):
            seg[t] = wa * later[t]
        p += m
    zeros += weight[u - 1] * (weight[u - 1] - 1) // 2
    inner = zeros  # zero distances within groups: not among the n entries
    bits = sq[:n].view(np.int64)
    for p in range(n):  # zero distances between groups (weighted)
        zeros += pw[p] if bits[p] == 0 else 0
    top = np.int64(0x7FF0000000000000)
    lo = top
    hi = np.int64(0)
    for p in range(n):  # the positive patterns' range (integer min/max: the loop vectorises)
        x = bits[p]
        lo = min(lo, x if x > 0 else top)
        hi = max(hi, x)
    count = k * (k - 1) // 2 - zeros
    if count == 0:
        return 1.0
    skip = zeros - inner
    half = count >> 1
    if count & 1:
        return np.sqrt(_select_weighted_pair(sq, pw, n, half, skip, keys, kw, hist, lo, hi)[0])
    a2, b2 = _select_weighted_pair(sq, pw, n, half - 1, skip, keys, kw, hist, lo, hi)
    return (np.sqrt(a2) + np.sqrt(b2)) / 2


@njit(cache=True)
def median_of_groups(xt, u, xu, weight, sq, pw, keys, kw, hist):  # pragma: no cover - numba
    """The median pairwise distance of ``xt`` [F, K] given its :func:`column_groups` (``u`` their count, -1 for
    none) and their :func:`representatives` ``xu`` (read only when ``u >= 0``): over the groups where they
    are few enough, else over every pair. Scratch as :func:`median_pairwise_distance_dedup`."""
    k = xt.shape[1]
    if u >= 0 and 2 <= k <= _EXACT_PAIRS_MAX_K and u * (u - 1) < GROUPED_BELOW * (k * (k - 1)):
        return _grouped_median(xu, k, weight, sq, pw, keys, kw, hist)
    return median_pairwise_distance_into(xt, sq, keys, hist)


@njit(cache=True)
def median_pairwise_distance_dedup(xt, sq, pw, keys, kw, hist, rep, weight, group):  # pragma: no cover - numba
    """:func:`samplers.greedy_map.median_pairwise_distance_into`, computed over distinct columns where that is cheaper.

    Scratch: ``sq`` float64, ``pw``, ``keys`` and ``kw`` int64 of at least
    ``min(K(K-1)/2, 8192)`` entries, ``hist`` int64 [greedy_map.RADIX_HIST_SIZE], ``rep``, ``weight`` and
    ``group`` int64 [>= K]. Same value bit for bit.
    """
    k = xt.shape[1]
    u = column_groups(xt, rep, weight, group) if 2 <= k <= _EXACT_PAIRS_MAX_K else -1
    xu = representatives(xt, u if 0 < u < k else 0, rep)  # the grouped way needs repeats (U < K)
    return median_of_groups(xt, u, xu, weight, sq, pw, keys, kw, hist)
