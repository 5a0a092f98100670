"""Fast greedy MAP inference for a DPP (Chen, Zhang, Zhou, NeurIPS 2018, Algorithm 1).

Kernel over candidates ``x_1..x_K`` (rows of ``features``)::

    L_ij = q_i q_j exp(-||x_i - x_j||^2 / (2 h^2))

Greedy MAP adds, one at a time, the item ``j`` maximising
``log det L_{Y+j} - log det L_Y = log d_j^2``. With the incremental Cholesky
factor ``c_j`` (row ``j`` of the factor restricted to the selected items):
after selecting ``i``,

    e_j = (L_ij - <c_i, c_j>) / d_i,     c_j <- [c_j, e_j],     d_j^2 <- d_j^2 - e_j^2

starting from ``d_j^2 = L_jj = q_j^2``. (The seed paper's eqs. 2.6-2.16 state
this with sign and index slips; Chen et al. is normative.)

This implementation never forms the ``K x K`` kernel: each step computes the
one row ``L_i,:`` it needs from the features. Time O(m K D + m^2 K), memory
O(m K) (the factor ``[m, K]``, row ``t`` = the ``t``-th coordinate of every
``c_j``, so the inner loops run over contiguous ``K``), float64 throughout, no
allocation inside the selection loop.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from perdpp.samplers.ieee_math import exp_nonpositive_scalar

_EXACT_PAIRS_MAX_K = 128
_SAMPLED_PAIRS = 8192


@njit(cache=True)
def _max_value(v, lanes):
    """Largest entry of ``v`` float64 [K] (-inf if empty); ``lanes`` float64 [8] scratch. O(K).

    LLVM does not vectorise a float max reduction here (numba's compare/select
    carries no no-NaN flag), so a single running max is one 4-cycle
    dependency chain per element. Eight independent running maxima (kept in
    registers) break the chain; exact, as max is order-independent.
    """
    n = v.shape[0]
    for lane in range(8):
        lanes[lane] = -np.inf
    j = 0
    while j + 8 <= n:
        for lane in range(8):
            x = v[j + lane]
            lanes[lane] = x if x > lanes[lane] else lanes[lane]
        j += 8
    best = -np.inf
    for lane in range(8):
        best = lanes[lane] if lanes[lane] > best else best
    while j < n:
        best = v[j] if v[j] > best else best
        j += 1
    return best


@njit(cache=True)
def _first_equal(v, value):
    """Lowest index j with ``v[j] == value`` (0 if none). O(K), exits early."""
    for j in range(v.shape[0]):
        if v[j] == value:
            return j
    return 0


@njit(cache=True)
def _argmax_first(v, lanes):
    """Index of the largest entry, the lowest on ties (as ``np.argmax``); no NaN allowed. ``lanes`` [8] scratch."""
    return _first_equal(v, _max_value(v, lanes))


@njit(cache=True)
def _finish_step(row, inv_di, ci, d2):
    """``ci = row / d_i``; ``d2 -= ci**2`` (one vectorised pass).

    ``row``, ``ci``, ``d2`` float64 [K]. O(K). ``d2`` entries of selected items
    are ``-inf`` and stay so.
    """
    for j in range(row.shape[0]):
        e = row[j] * inv_di
        ci[j] = e
        d2[j] = d2[j] - e * e


@njit(inline="always")
def _sq4(xt, xi, c, j):
    """``sum_{f=c}^{c+3} (xt[f, j] - xi[f])^2``, paired as ``(a + b) + (c + d)``; inlined into vector loops."""
    u0 = xt[c, j] - xi[c]
    u1 = xt[c + 1, j] - xi[c + 1]
    u2 = xt[c + 2, j] - xi[c + 2]
    u3 = xt[c + 3, j] - xi[c + 3]
    return (u0 * u0 + u1 * u1) + (u2 * u2 + u3 * u3)


@njit(cache=True)
def _kernel_row(xt, xi, scale, row):
    """``row[j] = exp(scale * ||x_j - x_i||^2)`` for all j; ``xt`` [D, K], ``xi`` [D] = x_i, ``row`` [K].

    O(K D), vectorised over K. Direct differences (exact for duplicates: d^2
    is then exactly 0). Four feature rows per pass so ``row`` is loaded and
    stored D/4 times, not D; the first pass stores without a zero fill and
    the last pass also takes the ``exp``, so neither the zeros nor the
    squared distances make a pass of their own.
    """
    d, k = xt.shape
    c = 0
    if d <= 4:
        for j in range(k):
            row[j] = 0.0
    else:  # the first pass stores (no zero fill to add to)
        for j in range(k):
            row[j] = _sq4(xt, xi, 0, j)
        c = 4
    while c + 4 < d:  # all but the last (up to) four feature rows
        for j in range(k):
            row[j] += _sq4(xt, xi, c, j)
        c += 4
    if d - c == 4:
        for j in range(k):
            row[j] = exp_nonpositive_scalar(scale * (row[j] + _sq4(xt, xi, c, j)))
        return
    while c < d:
        x0 = xi[c]
        f0 = xt[c]
        for j in range(k):
            u0 = f0[j] - x0
            row[j] += u0 * u0
        c += 1
    for j in range(k):
        row[j] = exp_nonpositive_scalar(scale * row[j])


@njit(cache=True)
def _project(cis, a, i, row):
    """``row -= a[:i] @ cis[:i]`` (the ``<c_i, c_j>`` of every j); ``cis`` [m, K], ``a`` [m], ``row`` [K].

    O(i K), vectorised over K; bound by reading the factor from L2. Eight
    factor rows per pass, a multiply and a subtraction each in row order (a
    chain per element), then one pass each for a remaining 4, 2
    and 1, so ``row`` is loaded and stored about i/8 + 3 times.
    """
    k = row.shape[0]
    t = 0
    while t + 8 <= i:
        a0 = a[t]
        a1 = a[t + 1]
        a2 = a[t + 2]
        a3 = a[t + 3]
        a4 = a[t + 4]
        a5 = a[t + 5]
        a6 = a[t + 6]
        a7 = a[t + 7]
        r0 = cis[t]
        r1 = cis[t + 1]
        r2 = cis[t + 2]
        r3 = cis[t + 3]
        r4 = cis[t + 4]
        r5 = cis[t + 5]
        r6 = cis[t + 6]
        r7 = cis[t + 7]
        for j in range(k):
            row[j] = (
                ((((((row[j] - a0 * r0[j]) - a1 * r1[j]) - a2 * r2[j]) - a3 * r3[j]) - a4 * r4[j]) - a5 * r5[j])
                - a6 * r6[j]
            ) - a7 * r7[j]
        t += 8
    if t + 4 <= i:
        a0 = a[t]
        a1 = a[t + 1]
        a2 = a[t + 2]
        a3 = a[t + 3]
        r0 = cis[t]
        r1 = cis[t + 1]
        r2 = cis[t + 2]
        r3 = cis[t + 3]
        for j in range(k):
            row[j] = (((row[j] - a0 * r0[j]) - a1 * r1[j]) - a2 * r2[j]) - a3 * r3[j]
        t += 4
    if t + 2 <= i:
        a0 = a[t]
        a1 = a[t + 1]
        r0 = cis[t]
        r1 = cis[t + 1]
        for j in range(k):
            row[j] = (row[j] - a0 * r0[j]) - a1 * r1[j]
        t += 2
    if t < i:
        a0 = a[t]
        r0 = cis[t]
        for j in range(k):
            row[j] -= a0 * r0[j]


@njit(cache=True)
def greedy_map_t(xt, quality, m, bandwidth, eps, out):
    """Greedy MAP on transposed features; returns the number of slots filled by quality.

    Args:
        xt: float64 [D, K] features, one column per candidate (contiguous rows).
        quality: float64 [K], ``q >= 0``.
        m: number of items to select, ``1 <= m <= K``.
        bandwidth: ``h > 0``.
        eps: stop the DPP stage when the best gain ``d^2 < eps`` (or ``d^2 <= 0``, which ``eps = 0`` admits).
        out: int64 [m], receives the selected indices in selection order.

    Once the best gain falls below ``eps`` (duplicates or a degenerate set) the
    remaining slots are filled by the highest-quality unselected candidates
    (lowest index on ties); the returned count says how many. The result is
    always ``m`` distinct indices. Time O(m K D + m^2 K), memory O(m K).
    Selected items are marked by ``d^2 = -inf``, which the update keeps.
    """
    d, k = xt.shape
    cis = np.empty((m, k), dtype=np.float64)
    d2 = np.empty(k, dtype=np.float64)
    row = np.empty(k, dtype=np.float64)
    a = np.empty(m, dtype=np.float64)
    xi = np.empty(d, dtype=np.float64)
    lanes = np.empty(8, dtype=np.float64)
    selected = np.zeros(k, dtype=np.bool_)
    uniform_q = True
    for j in range(k):
        d2[j] = quality[j] * quality[j]
        if quality[j] != 1.0:
            uniform_q = False
    neg_inv_two_h2 = -1.0 / (2.0 * bandwidth * bandwidth)
    best = _argmax_first(d2, lanes)
    filled = 0
    for i in range(m):
        if not (d2[best] >= eps and d2[best] > 0.0):
            filled = m - i
            for f in range(i, m):
                pick = -1
                pick_q = -np.inf
                for j in range(k):
                    if not selected[j] and quality[j] > pick_q:
                        pick_q = quality[j]
                        pick = j
                out[f] = pick
                selected[pick] = True
            break
        out[i] = best
        selected[best] = True
        if i == m - 1:
            break
        inv_di = 1.0 / np.sqrt(d2[best])
        # Kernel row of the chosen item, from the features.
        for c in range(d):
            xi[c] = xt[c, best]
        _kernel_row(xt, xi, neg_inv_two_h2, row)
        if not uniform_q:
            qi = quality[best]
            for j in range(k):
                row[j] *= qi * quality[j]
        for t in range(i):  # c_best, contiguous
            a[t] = cis[t, best]
        _project(cis, a, i, row)
        d2[best] = -np.inf  # selected: stays -inf through the update
        _finish_step(row, inv_di, cis[i], d2)
        best = _argmax_first(d2, lanes)
    return filled


@njit(cache=True)
def _all_pair_sq_dists(xt, out):
    """``out`` [K(K-1)/2] = squared distances of every pair (i < j), i-major; ``xt`` float64 [D, K].

    Vectorised over j: one contiguous slice per (i, four features). Each pair's
    squares are added one feature at a time in feature order, without FMA, as a
    scalar per-pair loop would, so the values are bit-identical to it. O(K^2 D).
    """
    d, k = xt.shape
    p = 0
    for i in range(k - 1):
        n = k - 1 - i
        seg = out[p : p + n]
        c = 0
        if d >= 1:  # the first feature stores (0 + u^2 == u^2): no zero fill
            x0 = xt[0, i]
            r0 = xt[0, i + 1 :]
            for j in range(n):
                u0 = r0[j] - x0
                seg[j] = u0 * u0
            c = 1
        else:
            seg[:] = 0.0
        while c + 4 <= d:
            x0 = xt[c, i]
            x1 = xt[c + 1, i]
            x2 = xt[c + 2, i]
            x3 = xt[c + 3, i]
            r0 = xt[c, i + 1 :]
            r1 = xt[c + 1, i + 1 :]
            r2 = xt[c + 2, i + 1 :]
            r3 = xt[c + 3, i + 1 :]
            for j in range(n):
                u0 = r0[j] - x0
                u1 = r1[j] - x1
                u2 = r2[j] - x2
                u3 = r3[j] - x3
                seg[j] = (((seg[j] + u0 * u0) + u1 * u1) + u2 * u2) + u3 * u3
            c += 4
        while c < d:
            x0 = xt[c, i]
            r0 = xt[c, i + 1 :]
            for j in range(n):
                u0 = r0[j] - x0
                seg[j] += u0 * u0
            c += 1
        p += n


_RADIX_BITS = 11
#: Entries of the radix selection's histogram scratch (four interleaved histograms of 2**_RADIX_BITS bins).
RADIX_HIST_SIZE = 4 << _RADIX_BITS
_SELECT_SMALL = 48


@njit(inline="always")
def radix_bins(lo, hi):
    """A radix level over the bit patterns ``[lo, hi]``: the shift that leaves at most ``2**_RADIX_BITS`` bins, and
    the number of bins."""
    span = hi - lo
    shift = 0
    while (span >> shift) >= (1 << _RADIX_BITS):
        shift += 1
    return shift, (span >> shift) + 1


@njit(inline="always")
def rank_bin(counts, rank):
    """The bin holding the ``rank``-th entry (0-based) of a histogram, and the count below it."""
    below = 0
    b = 0
    while below + counts[b] <= rank:
        below += counts[b]
        b += 1
    return b, below


@njit(cache=True)
def _select_positive_pair(v, n, rank, zeros, buf, hist, lo, hi):
    """The ``rank``-th and ``rank + 1``-th smallest (0-based) of the positive entries of ``v[:n]``.

    ``v`` float64, finite and >= 0, only read; ``zeros``: how many of its entries are 0
    (they are skipped); ``lo``/``hi``: the smallest and largest bit patterns (as int64)
    of its positive entries; ``rank + 1`` must be below their count, else the second
    value is inf. Radix selection on the bit patterns (for positive floats they order as
    the values): a histogram of ``_RADIX_BITS`` bits below the candidates' common prefix
    picks the bin holding the rank, the bin's entries are compacted into ``buf``, and the
    next level looks at the next bits; the last few candidates are sorted. The level at
    which the rank is the last entry of its bin also takes the smallest entry above the
    bin: that is the next order statistic. Exact; O(n) per level, at most 6 levels,
    usually 1-2. ``buf`` int64 [n], ``hist`` int64 [RADIX_HIST_SIZE] scratch.
    """
    src = v[:n].view(np.int64)
    cnt = n
    skip = zeros  # entries of src below lo (only at the first level: the zeros)
    nxt = np.int64(0x7FF0000000000000)  # the pattern of inf: no entry above found yet
    stepped = False
    while lo != hi:
        if cnt - skip <= _SELECT_SMALL:  # a few candidates left: insertion sort them, cheaper than a histogram
            m = 0
            for i in range(cnt):
                x = src[i]
                if x >= lo:
                    buf[m] = x
                    m += 1
            for i in range(1, m):
                x = buf[i]
                j = i
                while j > 0 and buf[j - 1] > x:
                    buf[j] = buf[j - 1]
                    j -= 1
                buf[j] = x
            if rank + 1 < m:
                nxt = buf[rank + 1]
            lo = buf[rank]
            return np.array([lo]).view(np.float64)[0], np.array([nxt]).view(np.float64)[0]
        shift, nbins = radix_bins(lo, hi)
        # Entries below lo (zeros) are counted into bin 0 and taken out of it afterwards. With many
        # entries per bin, four interleaved histograms: no increment waits on the one before.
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
                hist[((x0 if x0 > lo else lo) - lo) >> shift] += 1
                hist[nbins + (((x1 if x1 > lo else lo) - lo) >> shift)] += 1
                hist[2 * nbins + (((x2 if x2 > lo else lo) - lo) >> shift)] += 1
                hist[3 * nbins + (((x3 if x3 > lo else lo) - lo) >> shift)] += 1
                i += 4
        while i < cnt:
            x0 = src[i]
            hist[((x0 if x0 > lo else lo) - lo) >> shift] += 1
            i += 1
        if ways == 4:
            for b in range(nbins):
                hist[b] += (hist[nbins + b] + hist[2 * nbins + b]) + hist[3 * nbins + b]
        hist[0] -= skip
        b, below = rank_bin(hist, rank)
        rank -= below
        last = not stepped and rank + 1 == hist[b]  # the next order statistic lies above this bin
        base = lo
        new_lo = hi
        new_hi = lo
        m = 0
        if last:  # also the smallest entry above the bin; a loop of its own keeps the usual one lean
            stepped = True
            for i in range(cnt):
                x = src[i]
                key = (x - base) >> shift  # negative for the skipped entries
                if key == b:
                    buf[m] = x
                    m += 1
                    new_lo = x if x < new_lo else new_lo
                    new_hi = x if x > new_hi else new_hi
                elif key > b and x < nxt:
                    nxt = x
        else:
            for i in range(cnt):  # the bin is a small share: a branch that is rarely taken
                x = src[i]
                if ((x - base) >> shift) == b:
                    buf[m] = x
                    m += 1
                    new_lo = x if x < new_lo else new_lo
                    new_hi = x if x > new_hi else new_hi
        src = buf
        cnt = m
        skip = 0
        lo = new_lo
        hi = new_hi
    # Every candidate left equals lo; the next one is among them unless the rank is the last.
    if not stepped and rank + 1 < cnt - skip:
        nxt = lo
    return np.array([lo]).view(np.float64)[0], np.array([nxt]).view(np.float64)[0]


@njit(cache=True)
def _median_positive_sq(sq, n, zeros, buf, hist, lo, hi):
    """Median of ``sqrt`` of the positive entries of ``sq[:n]``, equal to numba's ``np.median`` of them rooted.

    ``zeros``: the number of zero entries (left out); ``lo``/``hi``: the smallest and
    largest bit patterns among the positive ones (as int64). ``sqrt`` is monotone, so the
    order statistics of the roots are the roots of the order statistics: only the one or
    two middle values are rooted. For an even count the two middle roots are averaged as
    ``(a + b) / 2``, numba's formula.
    """
    count = n - zeros
    half = count >> 1
    if count & 1:
        return np.sqrt(_select_positive_pair(sq, n, half, zeros, buf, hist, lo, hi)[0])
    a2, b2 = _select_positive_pair(sq, n, half - 1, zeros, buf, hist, lo, hi)
    return (np.sqrt(a2) + np.sqrt(b2)) / 2


@njit(cache=True)
def _sampled_pair_sq_dists(xt, out):
    """``out`` [n] = squared distances of n pairs drawn by a fixed xorshift sequence (i != j).

    The candidates are first copied row-major, so each pair reads two
    contiguous rows instead of 2 D scattered entries of ``xt`` [D, K].
    """
    d, k = xt.shape
    x = np.empty((k, d), dtype=np.float64)
    for c in range(d):
        for j in range(k):
            x[j, c] = xt[c, j]
    state = np.uint64(0x9E3779B97F4A7C15)
    for p in range(out.shape[0]):
        state ^= state << np.uint64(13)
        state ^= state >> np.uint64(7)
        state ^= state << np.uint64(17)
        i = np.int64(state % np.uint64(k))
        state ^= state << np.uint64(13)
        state ^= state >> np.uint64(7)
        state ^= state << np.uint64(17)
        j = np.int64(state % np.uint64(k - 1))
        if j >= i:
            j += 1
        xi = x[i]
        xj = x[j]
        acc = 0.0
        for c in range(d):
            diff = xi[c] - xj[c]
            acc += diff * diff
        out[p] = acc


@njit(cache=True)
def median_pairwise_distance_t(xt):
    """Median Euclidean distance between distinct-position candidates, zeros excluded.

    ``xt`` float64 [D, K]. Exact over all pairs when ``K <= 128``; above that
    the median of 8192 pairs chosen by a fixed xorshift sequence (deterministic,
    independent of any generator; relative error ~1-2%), because the exact
    median would cost O(K^2 D), more than the greedy MAP itself. Returns 1.0
    when every distance is 0 (all candidates identical: any bandwidth gives the
    same all-ones kernel).
    """
    k = xt.shape[1]
    n = _SAMPLED_PAIRS if k > _EXACT_PAIRS_MAX_K else max(k * (k - 1) // 2, 1)
    return median_pairwise_distance_into(
        xt, np.empty(n, dtype=np.float64), np.empty(n, dtype=np.int64), np.empty(RADIX_HIST_SIZE, dtype=np.int64)
    )


@njit(cache=True)
def median_pairwise_distance_into(xt, sq, buf, hist):
    """:func:`median_pairwise_distance_t` with caller-owned scratch (no allocation in a loop over groups).

    ``sq`` float64 and ``buf`` int64 of at least ``min(K(K-1)/2, 8192)`` entries
    (``K <= 128``: all pairs; else 8192 sampled), ``hist`` int64 [RADIX_HIST_SIZE].
    The squared distances are computed vectorised over candidates (all pairs) or
    from a row-major copy (sampled pairs); the middle order statistics of the
    nonzero ones are selected on the squares (:func:`_median_positive_sq`), so
    only one or two square roots are taken.
    """
    k = xt.shape[1]
    if k < 2:
        return 1.0
    if k <= _EXACT_PAIRS_MAX_K:
        n = k * (k - 1) // 2
        _all_pair_sq_dists(xt, sq[:n])
    else:
        n = _SAMPLED_PAIRS
        _sampled_pair_sq_dists(xt, sq[:n])
    keys = sq[:n].view(np.int64)
    zeros = 0
    for p in range(n):  # zero distances (duplicates): a positive float's pattern is > 0, +0.0's is 0
        zeros += 1 if keys[p] == 0 else 0
    top = np.int64(0x7FF0000000000000)  # above every finite positive pattern
    lo = top
    hi = np.int64(0)
    for p in range(n):  # the positive patterns' range, read only (integer min/max: the loop vectorises)
        x = keys[p]
        lo = min(lo, x if x > 0 else top)
        hi = max(hi, x)
    if zeros == n:
        return 1.0
    return _median_positive_sq(sq, n, zeros, buf, hist, lo, hi)


_EXPONENT_BITS = np.int64(0x7FF0000000000000)  # all set: inf or NaN


@njit(cache=True)
def _transpose_finite(x, xt):
    """``xt[c, j] = x[j, c]`` (``x`` float64 [K, D], ``xt`` [D, K]); False if any entry is NaN or inf.

    A transposing copy in blocks of 16 candidates (their rows stay in L1 while
    they are scattered), then the finiteness check on the bit patterns (an
    integer test that vectorises), in place of ``np.isfinite`` plus
    ``np.ascontiguousarray(x.T)``. O(K D).
    """
    k, d = x.shape
    j0 = 0
    while j0 + 16 <= k:
        for c in range(d):
            for jj in range(16):
                xt[c, j0 + jj] = x[j0 + jj, c]
        j0 += 16
    for j in range(j0, k):
        for c in range(d):
            xt[c, j] = x[j, c]
    bad = 0
    bits = x.reshape(-1).view(np.int64)
    for j in range(bits.shape[0]):
        bad |= (bits[j] & _EXPONENT_BITS) == _EXPONENT_BITS
    return bad == 0


def _prepare(
    features: np.ndarray, m: int, bandwidth: float | None, quality: np.ndarray | None, eps: float
) -> tuple[np.ndarray, np.ndarray, float]:
    x = np.asarray(features, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 1:
        raise ValueError(f"features must be a non-empty [K, D] array, got shape {x.shape}")
    xt = np.empty((x.shape[1], x.shape[0]), dtype=np.float64)
    if not _transpose_finite(np.ascontiguousarray(x), xt):
        raise ValueError("features contain NaN or inf")
    k = x.shape[0]
    if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or not 1 <= m <= k:
        raise ValueError(f"m must be an integer in [1, K={k}], got {m!r}")
    if quality is None:
        q = np.ones(k, dtype=np.float64)
    else:
        q = np.ascontiguousarray(quality, dtype=np.float64)
        if q.shape != (k,) or not np.all(np.isfinite(q)) or np.any(q < 0):
            raise ValueError(f"quality must be finite, >= 0 and of shape ({k},)")
    if not (np.isfinite(eps) and eps >= 0):
        raise ValueError(f"eps must be finite and >= 0, got {eps!r}")
    if bandwidth is None:
        h = float(median_pairwise_distance_t(xt))
    else:
        h = float(bandwidth)
        if not (np.isfinite(h) and h > 0):
            raise ValueError(f"bandwidth must be finite and > 0, got {bandwidth!r}")
        if not 2.0 * h * h > 0.0:  # the kernel divides by 2 h^2, which underflows to 0 below ~1e-154
            raise ValueError(f"bandwidth {bandwidth!r} is too small (2 h^2 underflows to 0; use h >= 1e-150)")
    return xt, q, h


def median_bandwidth(features: np.ndarray) -> float:
    """The default bandwidth: median pairwise distance of the rows of ``features`` [K, D] (zeros excluded)."""
    x = np.asarray(features, dtype=np.float64)
    return float(median_pairwise_distance_t(np.ascontiguousarray(x.T)))


def greedy_map_stats(
    features: np.ndarray, m: int, bandwidth: float | None = None, quality: np.ndarray | None = None, eps: float = 1e-10
) -> tuple[np.ndarray, int]:
    """Like :func:`greedy_map`, also returning how many of the ``m`` were filled by quality."""
    xt, q, h = _prepare(features, m, bandwidth, quality, eps)
    out = np.empty(int(m), dtype=np.int64)
    filled = greedy_map_t(xt, q, int(m), h, float(eps), out)
    return out, int(filled)


def greedy_map(
    features: np.ndarray, m: int, bandwidth: float | None = None, quality: np.ndarray | None = None, eps: float = 1e-10
) -> np.ndarray:
    """Select ``m`` diverse rows of ``features`` [K, D] by greedy DPP MAP (Chen et al. 2018).

    Args:
        features: [K, D] float, one candidate per row.
        m: number to select, ``1 <= m <= K``.
        bandwidth: Gaussian kernel width ``h``; None = median pairwise
            distance among the candidates, zero distances excluded.
        quality: [K] ``q >= 0``; None means ``q = 1`` (pure diversity).
        eps: threshold on the gain ``d^2`` below which the rest is filled by
            highest quality (lowest index on ties); see :func:`greedy_map_stats`
            for the count.

    Returns:
        int64 [m], distinct indices into ``features`` in selection order (ties
        in gain go to the lowest index). O(m^2 K + m K D) time, O(m K) memory.
    """
    return greedy_map_stats(features, m, bandwidth, quality, eps)[0]
