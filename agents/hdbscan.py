"""HDBSCAN labels for small banks: an exact numba port of ``sklearn.cluster.HDBSCAN``.

The memory bank of the elastic step is refitted thousands of times per run on a few
hundred points; sklearn spends most of such a fit in Python and validation around
tens of microseconds of arithmetic. This module computes the same labels as
``HDBSCAN(min_cluster_size, min_samples).fit_predict(x)`` with the Euclidean metric
and the defaults (``cluster_selection_method="eom"``, ``allow_single_cluster=False``,
``cluster_selection_epsilon=0``, ``max_cluster_size=None``, ``alpha=1``), label ids
included, by following scikit-learn's path step by step (version ``SKLEARN_VERSION``,
``sklearn/cluster/_hdbscan``):

1. core distance of a point = distance to its ``min_samples``-th nearest neighbour,
   the point itself counted (``NearestNeighbors.kneighbors``);
2. Prim's tree of mutual-reachability distances ``max(core_i, core_j, d_ij)`` from
   node 0 with sklearn's strict comparisons (``mst_from_data_matrix``);
3. the tree's edges ordered by weight, ties by the order Prim's scan added them
   (a stable sort). sklearn calls numpy's default ``argsort``, an unstable sort
   whose tie order depends on the machine's SIMD path (numpy has AVX2 and
   AVX-512 sorts), so on tied weights sklearn's labels differ between CPUs; this
   port's do not, and equal sklearn's wherever no two edge weights tie;
4. single linkage, the condensed tree in sklearn's breadth-first row order, the
   stabilities summed in that order, excess-of-mass selection and the labelling
   union-find with sklearn's union-by-rank.

Distances are ``sqrt(sum_c (x_ic - x_jc)^2)`` summed in feature order without
fused multiply-adds, as sklearn's ``euclidean_dist``; every comparison is made on
those rooted values. Steps 1-2 and 4 are numba kernels over a stack of banks, step
3 is one stable ``np.argsort`` over the banks between them. A caller that refits a slowly changing
bank keeps the distance matrix (:func:`distance_rows` for the points that changed) and
the core distances (:func:`update_core_distances`) and calls :func:`labels_from_distances`;
:func:`hdbscan_labels` computes everything.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: The scikit-learn release whose HDBSCAN this port follows (tested against the installed one).
SKLEARN_VERSION = "1.9.1"


@njit(cache=True)
def distance_rows_stack(x, rows, dist):
    """:func:`distance_rows` for a stack of banks: ``x`` float32/64 [S, n, D], ``dist`` float64 [S, N, N].

    The points are widened to float64 (exactly) and transposed per bank first.
    """
    n_banks, n, d = x.shape
    xt = np.empty((d, n), dtype=np.float64)
    for s in range(n_banks):
        for j in range(n):
            for c in range(d):
                xt[c, j] = x[s, j, c]
        distance_rows(xt, rows, dist[s])


@njit(cache=True)
def distance_rows(xt, rows, dist):
    """``dist[r, j] = dist[j, r] = ||x_r - x_j||`` for every ``r`` in ``rows`` and every point j.

    ``xt`` float64 [D, n] (one point per column), ``dist`` float64 [>= n, >= n].
    Vectorised over j; each pair's squares are summed in feature order from 0, as
    sklearn's scalar ``euclidean_dist`` does, so the values are bit-identical to it
    and do not depend on which of the two points is the row (``(a - b)^2 == (b - a)^2``).
    A caller that keeps ``dist`` between fits recomputes only the rows of the
    points that changed. O(len(rows) n D).
    """
    d, n = xt.shape
    for r in rows:
        row = dist[r, :n]
        x0 = xt[0, r]
        c0 = xt[0]
        for j in range(n):
            u = x0 - c0[j]
            row[j] = u * u
        for c in range(1, d):
            xc = xt[c, r]
            col = xt[c]
            for j in range(n):
                u = xc - col[j]
                row[j] += u * u
        for j in range(n):
            row[j] = np.sqrt(row[j])
        for j in range(n):
            dist[j, r] = row[j]


_LANES = 16


@njit(cache=True)
def _kth_smallest(v, n, k, low):
    """The ``k``-th smallest of ``v[:n]`` (``k <= n``): insertion into the ``k`` smallest so far, ``low`` [k]."""
    m = 0
    thr = np.inf
    for j in range(n):
        x = v[j]
        if x >= thr:
            continue
        p = m if m < k else k - 1
        while p > 0 and low[p - 1] > x:
            low[p] = low[p - 1]
            p -= 1
        low[p] = x
        if m < k:
            m += 1
        if m == k:
            thr = low[k - 1]
    return low[k - 1]


@njit(cache=True)
def _core_of_row(row, n, k, low, lanes, cand):
    """The ``k``-th smallest of ``row[:n]``.

    The minima of ``_LANES`` interleaved lanes are k distinct entries where
    ``k <= _LANES``, so their k-th smallest bounds the row's k-th smallest from above;
    one vectorised pass takes the lane minima, one branch-free pass keeps the entries
    at or below the bound (a handful, ties included), and the k-th smallest of those
    is the row's. Exact. ``lanes`` [_LANES], ``cand`` [n], ``low`` [k] scratch.
    """
    if k > _LANES or n < 2 * _LANES:
        return _kth_smallest(row, n, k, low)
    for lane in range(_LANES):
        lanes[lane] = np.inf
    j = 0
    while j + _LANES <= n:
        for lane in range(_LANES):
            x = row[j + lane]
            lanes[lane] = x if x < lanes[lane] else lanes[lane]
        j += _LANES
    bound = _kth_smallest(lanes, _LANES, k, low)
    cnt = 0
    for j in range(n):
        x = row[j]
        cand[cnt] = x
        cnt += 1 if x <= bound else 0
    return _kth_smallest(cand, cnt, k, low)


@njit(cache=True)
def _core_distances(dist, s, n, k, core, low, lanes, cand):
    """``core[i]`` = the ``k``-th smallest of ``dist[s, i, :n]`` (the point itself, at 0, counted). O(n^2)."""
    for i in range(n):
        core[i] = _core_of_row(dist[s, i, :n], n, k, low, lanes, cand)


@njit(cache=True)
def update_core_distances(dist, n, k, core, rows, old_cols):  # pragma: no cover - numba
    """Core distances ``core`` float64 [S, n] (in place) after the points ``rows`` [R] of every bank changed.

    ``core`` holds the core distances before the change and ``old_cols`` float64 [S, n, R]
    the old ``dist[s, :, rows]``; ``dist`` holds the new distances. A point's k-th smallest
    distance stays the same when every changed distance of it, old and new, is above it
    (the entries at or below it are then the same multiset), so only the changed points and
    the points with a changed distance at or below their core distance are recomputed.
    Exact; O(S n (R + n m)) for m recomputed rows.
    """
    n_banks = dist.shape[0]
    r_count = rows.shape[0]
    low = np.empty(k, dtype=np.float64)
    lanes = np.empty(_LANES, dtype=np.float64)
    cand = np.empty(n, dtype=np.float64)
    changed = np.zeros(n, dtype=np.bool_)
    for t in range(r_count):
        changed[rows[t]] = True
    for s in range(n_banks):
        for i in range(n):
            c = core[s, i]
            redo = changed[i]
            t = 0
            while not redo and t < r_count:
                redo = old_cols[s, i, t] <= c or dist[s, i, rows[t]] <= c
                t += 1
            if redo:
                core[s, i] = _core_of_row(dist[s, i, :n], n, k, low, lanes, cand)


@njit(cache=True)
def core_distances_stack(dist, n, k, core):  # pragma: no cover - numba
    """``core[s, i]`` = the ``k``-th smallest of ``dist[s, i, :n]`` for every bank ``s``. O(S n^2)."""
    low = np.empty(k, dtype=np.float64)
    lanes = np.empty(_LANES, dtype=np.float64)
    cand = np.empty(n, dtype=np.float64)
    for s in range(dist.shape[0]):
        _core_distances(dist, s, n, k, core[s], low, lanes, cand)


@njit(cache=True)
def _prim(dist, s, n, core, src, dst, weight, reach, sources, core_open, lanes):
    """Prim's minimum spanning tree of mutual reachability, as sklearn's ``mst_from_data_matrix``. O(n^2).

    Distances ``dist[s, :n, :n]``. Starts at node 0; edge ``i`` is ``(src[i], dst[i], weight[i])`` in
    the order added. sklearn's scan keeps, per node j outside the tree, ``reach_j = min(reach_j, mrd)``
    (source replaced only when ``mrd < reach_j``) and takes the first j with the
    smallest updated ``reach_j``; here that is two vector passes: the update, then a
    first-argmin. Tree nodes get ``core_open = inf`` (their ``mrd`` is inf, never an
    update) and ``reach = inf`` (never the argmin: outside nodes have finite reach).
    """
    for j in range(n):
        reach[j] = np.inf
        sources[j] = 1
        core_open[j] = core[j]
    current = 0
    for i in range(n - 1):
        core_open[current] = np.inf
        reach[current] = np.inf
        core_cur = core[current]
        row = dist[s, current, :n]
        for j in range(n):
            m = row[j]
            cj = core_open[j]
            m = cj if cj > m else m
            m = core_cur if core_cur > m else m
            upd = m < reach[j]
            reach[j] = m if upd else reach[j]
            sources[j] = current if upd else sources[j]
        best = _min_value(reach, lanes)
        new = 0
        for j in range(n):
            if reach[j] == best:
                new = j
                break
        src[i] = sources[new]
        dst[i] = new
        weight[i] = best
        current = new


@njit(cache=True)
def _min_value(v, lanes):
    """Smallest entry of ``v`` (eight running minima, so the reduction vectorises; exact). O(n)."""
    n = v.shape[0]
    for lane in range(8):
        lanes[lane] = np.inf
    j = 0
    while j + 8 <= n:
        for lane in range(8):
            x = v[j + lane]
            lanes[lane] = x if x < lanes[lane] else lanes[lane]
        j += 8
    best = np.inf
    for lane in range(8):
        best = lanes[lane] if lanes[lane] < best else best
    while j < n:
        best = v[j] if v[j] < best else best
        j += 1
    return best


@njit(cache=True)
def _spanning_trees(dist, n, core, src, dst, weight):
    """Step 2 for a stack of banks: ``dist`` float64 [S, >= n, >= n] (the first n points of each) and their
    core distances ``core`` [S, n]; writes ``src``, ``dst``, ``weight`` [S, n-1]."""
    n_banks = dist.shape[0]
    reach = np.empty(n, dtype=np.float64)
    sources = np.empty(n, dtype=np.int64)
    core_open = np.empty(n, dtype=np.float64)
    lanes = np.empty(8, dtype=np.float64)
    for s in range(n_banks):
        _prim(dist, s, n, core[s], src[s], dst[s], weight[s], reach, sources, core_open, lanes)


@njit(cache=True)
def _find(parent, x):
    """Root of ``x`` in a linkage union-find (``parent == -1`` at a root), with path shortcuts."""
    root = x
    while parent[root] != -1:
        root = parent[root]
    while parent[x] != -1 and parent[x] != root:
        nxt = parent[x]
        parent[x] = root
        x = nxt
    return root


@njit(cache=True)
def _single_linkage(src, dst, weight, order, left, right, value, size):
    """Single-linkage tree of the sorted edges, as ``make_single_linkage``. O(n alpha(n))."""
    n = src.shape[0] + 1
    parent = np.full(2 * n - 1, -1, dtype=np.int64)
    csize = np.zeros(2 * n - 1, dtype=np.int64)
    csize[:n] = 1
    nxt = n
    for i in range(n - 1):
        e = order[i]
        a = _find(parent, src[e])
        b = _find(parent, dst[e])
        left[i] = a
        right[i] = b
        value[i] = weight[e]
        size[i] = csize[a] + csize[b]
        parent[a] = nxt
        parent[b] = nxt
        csize[nxt] = csize[a] + csize[b]
        nxt += 1


@njit(cache=True)
def _bfs(left, right, n, root, out):
    """Breadth-first order of the subtree at ``root`` (``bfs_from_hierarchy``) into ``out``; returns its length."""
    out[0] = root
    head = 0
    tail = 1
    while head < tail:
        node = out[head]
        head += 1
        if node >= n:
            out[tail] = left[node - n]
            out[tail + 1] = right[node - n]
            tail += 2
    return tail


@njit(cache=True)
def _shed(left, right, n, top, parent_label, lam, ignore, queue, c_parent, c_child, c_value, c_size, rows):
    """Rows ``(parent_label, point, lam, 1)`` for every point under ``top`` in BFS order; marks the subtree."""
    cnt = _bfs(left, right, n, top, queue)
    for q in range(cnt):
        sub = queue[q]
        if sub < n:
            c_parent[rows] = parent_label
            c_child[rows] = sub
            c_value[rows] = lam
            c_size[rows] = 1
            rows += 1
        ignore[sub] = True
    return rows


@njit(cache=True)
def _condense(left, right, value, size, min_cluster_size, c_parent, c_child, c_value, c_size):
    """The condensed tree in ``_condense_tree``'s row order; returns the number of rows."""
    n = left.shape[0] + 1
    root = 2 * (n - 1)
    order = np.empty(root + 1, dtype=np.int64)
    queue = np.empty(root + 1, dtype=np.int64)
    cnt = _bfs(left, right, n, root, order)
    relabel = np.empty(root + 1, dtype=np.int64)
    relabel[root] = n
    ignore = np.zeros(root + 1, dtype=np.bool_)
    next_label = n + 1
    rows = 0
    for q in range(cnt):
        node = order[q]
        if ignore[node] or node < n:
            continue
        h = node - n
        lft = left[h]
        rgt = right[h]
        distance = value[h]
        lam = 1.0 / distance if distance > 0.0 else np.inf
        lcount = size[lft - n] if lft >= n else 1
        rcount = size[rgt - n] if rgt >= n else 1
        if lcount >= min_cluster_size and rcount >= min_cluster_size:
            relabel[lft] = next_label
            next_label += 1
            c_parent[rows] = relabel[node]
            c_child[rows] = relabel[lft]
            c_value[rows] = lam
            c_size[rows] = lcount
            rows += 1
            relabel[rgt] = next_label
            next_label += 1
            c_parent[rows] = relabel[node]
            c_child[rows] = relabel[rgt]
            c_value[rows] = lam
            c_size[rows] = rcount
            rows += 1
        elif lcount < min_cluster_size and rcount < min_cluster_size:
            rows = _shed(
                left, right, n, lft, relabel[node], lam, ignore, queue, c_parent, c_child, c_value, c_size, rows
            )
            rows = _shed(
                left, right, n, rgt, relabel[node], lam, ignore, queue, c_parent, c_child, c_value, c_size, rows
            )
        elif lcount < min_cluster_size:
            relabel[rgt] = relabel[node]
            rows = _shed(
                left, right, n, lft, relabel[node], lam, ignore, queue, c_parent, c_child, c_value, c_size, rows
            )
        else:
            relabel[lft] = relabel[node]
            rows = _shed(
                left, right, n, rgt, relabel[node], lam, ignore, queue, c_parent, c_child, c_value, c_size, rows
            )
    return rows


@njit(cache=True)
def _tuf_find(tuf_parent, x):
    """Root in the labelling union-find (``TreeUnionFind.find``: a root is its own parent)."""
    root = x
    while tuf_parent[root] != root:
        root = tuf_parent[root]
    while tuf_parent[x] != root:
        nxt = tuf_parent[x]
        tuf_parent[x] = root
        x = nxt
    return root


@njit(cache=True)
def _select_and_label(c_parent, c_child, c_value, c_size, rows, n, labels):
    """Stabilities, excess-of-mass selection and labels (``_compute_stability``, ``_get_clusters``,
    ``_do_labelling``) of a condensed tree of ``rows`` rows over ``n`` points; writes ``labels`` [n]."""
    smallest = n  # the root cluster: the smallest parent label
    largest_parent = n
    largest_child = n
    for r in range(rows):
        largest_parent = max(largest_parent, c_parent[r])
        largest_child = max(largest_child, c_child[r])
    births = np.full(largest_child + 1, np.nan)
    for r in range(rows):
        births[c_child[r]] = c_value[r]
    births[smallest] = 0.0
    stability = np.zeros(largest_parent - smallest + 1)
    for r in range(rows):
        p = c_parent[r]
        stability[p - smallest] += (c_value[r] - births[p]) * np.float64(c_size[r])
    # EOM over the non-root clusters, largest label first (labels are a topological order).
    n_clusters = largest_parent - smallest + 1
    is_cluster = np.ones(n_clusters, dtype=np.bool_)
    is_cluster[0] = False  # the root is never selected (allow_single_cluster=False)
    for node in range(largest_parent, smallest, -1):
        sub = 0.0
        has_child = False
        for r in range(rows):
            if c_size[r] > 1 and c_parent[r] == node:
                child_stab = stability[c_child[r] - smallest]
                sub = child_stab if not has_child else sub + child_stab
                has_child = True
        if sub > stability[node - smallest]:
            is_cluster[node - smallest] = False
            stability[node - smallest] = sub
        else:
            _unselect_descendants(c_parent, c_child, c_size, rows, node, smallest, is_cluster)
    label_of = np.full(n_clusters, -1, dtype=np.int64)
    k = 0
    for c in range(n_clusters):
        if is_cluster[c]:
            label_of[c] = k
            k += 1
    # Labelling union-find over every node id, rows in order, children that are not selected.
    size_uf = largest_parent + 1
    tuf_parent = np.arange(size_uf)
    rank = np.zeros(size_uf, dtype=np.int64)
    for r in range(rows):
        child = c_child[r]
        if child >= smallest and is_cluster[child - smallest]:
            continue
        xr = _tuf_find(tuf_parent, c_parent[r])
        yr = _tuf_find(tuf_parent, child)
        if rank[xr] < rank[yr]:
            tuf_parent[xr] = yr
        elif rank[xr] > rank[yr]:
            tuf_parent[yr] = xr
        else:
            tuf_parent[yr] = xr
            rank[xr] += 1
    for i in range(n):
        c = _tuf_find(tuf_parent, i)
        if c == smallest:
            labels[i] = -1
        else:
            if c < smallest or label_of[c - smallest] < 0:
                raise RuntimeError("hdbscan: a point's component is not a selected cluster")
            labels[i] = label_of[c - smallest]


@njit(cache=True)
def _unselect_descendants(c_parent, c_child, c_size, rows, node, smallest, is_cluster):
    """``is_cluster = False`` for every cluster below ``node`` (``bfs_from_cluster_tree``)."""
    stack = np.empty(rows + 1, dtype=np.int64)
    stack[0] = node
    top = 1
    while top > 0:
        top -= 1
        cur = stack[top]
        for r in range(rows):
            if c_size[r] > 1 and c_parent[r] == cur:
                is_cluster[c_child[r] - smallest] = False
                stack[top] = c_child[r]
                top += 1


@njit(cache=True)
def _labels_from_trees(src, dst, weight, order, min_cluster_size, labels):
    """Step 4 for a stack of banks: sorted edges ``[S, n-1]`` -> ``labels`` int64 [S, n]."""
    n_banks, m = src.shape
    n = m + 1
    left = np.empty(m, dtype=np.int64)
    right = np.empty(m, dtype=np.int64)
    value = np.empty(m, dtype=np.float64)
    size = np.empty(m, dtype=np.int64)
    cap = 3 * n
    c_parent = np.empty(cap, dtype=np.int64)
    c_child = np.empty(cap, dtype=np.int64)
    c_value = np.empty(cap, dtype=np.float64)
    c_size = np.empty(cap, dtype=np.int64)
    for s in range(n_banks):
        _single_linkage(src[s], dst[s], weight[s], order[s], left, right, value, size)
        rows = _condense(left, right, value, size, min_cluster_size, c_parent, c_child, c_value, c_size)
        _select_and_label(c_parent, c_child, c_value, c_size, rows, n, labels[s])


def check_params(n_points: int, min_cluster_size: int, min_samples: int | None) -> int:
    """The effective ``min_samples``; ValueError where sklearn's ``fit`` refuses the input."""
    if min_cluster_size < 2:
        raise ValueError(f"min_cluster_size must be >= 2, got {min_cluster_size}")
    k = min_cluster_size if min_samples is None else int(min_samples)
    if k < 1:
        raise ValueError(f"min_samples must be >= 1, got {k}")
    if n_points < 2:
        raise ValueError(f"n_samples={n_points} while HDBSCAN requires more than one sample")
    if k > n_points:
        raise ValueError(f"min_samples ({k}) must be at most the number of samples in X ({n_points})")
    return k


def labels_from_distances(
    dist: np.ndarray, n: int, min_cluster_size: int, min_samples: int | None = None, core: np.ndarray | None = None
) -> np.ndarray:
    """Labels int64 ``[S, n]`` of ``S`` banks given their distances ``dist`` float64 ``[S, >= n, >= n]``.

    ``dist[s, :n, :n]`` must hold :func:`distance_rows` of bank s's first ``n`` points
    (kept by the caller between fits). ``core`` float64 ``[S, n]``: their core distances
    where the caller keeps them (:func:`update_core_distances`); None computes them. O(S n^2).
    """
    k = check_params(n, int(min_cluster_size), min_samples)
    n_banks = dist.shape[0]
    if core is None:
        core = np.empty((n_banks, n), dtype=np.float64)
        core_distances_stack(dist, n, k, core)
    src = np.empty((n_banks, n - 1), dtype=np.int64)
    dst = np.empty((n_banks, n - 1), dtype=np.int64)
    weight = np.empty((n_banks, n - 1), dtype=np.float64)
    _spanning_trees(dist, n, core, src, dst, weight)
    # Step 3: a stable order (ties in the order the edges were added), the same on every CPU.
    order = np.argsort(weight, axis=1, kind="stable")
    labels = np.empty((n_banks, n), dtype=np.int64)
    _labels_from_trees(src, dst, weight, order, int(min_cluster_size), labels)
    return labels


def hdbscan_labels_stack(x: np.ndarray, min_cluster_size: int, min_samples: int | None = None) -> np.ndarray:
    """Labels int64 ``[S, n]`` of ``S`` independent banks ``x`` ``[S, n, D]`` (finite floats).

    Bank ``s`` gets exactly ``HDBSCAN(min_cluster_size, min_samples).fit_predict(x[s])``
    (``-1`` = noise). O(S n^2 D). ``min_samples=None`` means ``min_cluster_size``.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 3:
        raise ValueError(f"x must be [S, n, D], got shape {x.shape}")
    n_banks, n, _ = x.shape
    check_params(n, int(min_cluster_size), min_samples)
    dist = np.empty((n_banks, n, n), dtype=np.float64)
    rows = np.arange(n)
    for s in range(n_banks):
        distance_rows(np.ascontiguousarray(x[s].T), rows, dist[s])
    return labels_from_distances(dist, n, min_cluster_size, min_samples)


def hdbscan_labels(x: np.ndarray, min_cluster_size: int, min_samples: int | None = None) -> np.ndarray:
    """Labels int64 ``[n]`` of one bank ``x`` ``[n, D]``: ``HDBSCAN(...).fit_predict(x)``, see the module docstring."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"x must be [n, D], got shape {x.shape}")
    return hdbscan_labels_stack(x[None], min_cluster_size, min_samples)[0]
