"""A float64 sum tree with a companion min tree, as numba kernels on plain arrays.

Shape of the tree: fan-out 8, all leaves on one level. Eight float64 children
are exactly one 64-byte cache line, so a root-to-leaf walk or an update costs
one line per level: 7 levels for a million leaves instead of 20 in a binary
tree. Level ``l`` (``0 <= l <= depth``) holds ``8**l`` nodes starting at
``offsets[l]`` (level 0, the root, is padded to 8 entries so every level
starts on a line); the children of node ``k`` of level ``l`` are the eight
entries ``offsets[l+1] + 8k .. + 7``. Leaf ``i`` is slot ``i`` of the storage.

Invariants (for each group ``s``):

* ``sums[s, node]`` is the float64 sum of its children in the fixed pairwise
  order ``((0+1)+(2+3))+((4+5)+(6+7))``, recomputed from the children (never
  adjusted by deltas), so round-off cannot drift over time and
  the tree is a deterministic function of the leaves.
* ``mins[s, node]`` (internal nodes only; the leaf level of ``mins`` is
  unused) is the smallest positive leaf below it, ``+inf`` if none: a leaf
  with priority 0 (empty or unsampleable) is never drawn, so the root is the
  smallest priority that can actually be drawn.

Several groups (lockstep seeds) share one array ``[S, size]``; kernels take
group indices. All randomness is drawn by the caller and passed in.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from perdpp.samplers._aligned import aligned_full

FANOUT = 8
_LOG_FANOUT = 3
_TOP = FANOUT * FANOUT  # nodes on level 2


def tree_layout(capacity: int) -> tuple[int, np.ndarray]:
    """``(depth, offsets)`` for a tree with at least ``capacity`` leaves.

    ``offsets`` int64 [depth + 2]: start of each level, plus the total size.
    """
    if capacity < 1:
        raise ValueError(f"capacity must be >= 1, got {capacity}")
    depth = 1
    while FANOUT**depth < capacity:
        depth += 1
    offsets = np.zeros(depth + 2, dtype=np.int64)
    for level in range(depth + 1):
        offsets[level + 1] = offsets[level] + max(FANOUT, FANOUT**level)
    return depth, offsets


@njit(cache=True, inline="always")
def set_leaf(sums, mins, offsets, depth, s, leaf, value):
    """Set leaf ``leaf`` of group ``s`` (no propagation); ``value`` finite and >= 0. O(1).

    The min tree has no leaf level of its own: the leaves' parents take their
    minimum straight from the leaf sums (see :func:`_recompute_bottom`), which
    saves a cache miss per update on the largest level.
    """
    sums[s, offsets[depth] + leaf] = value


@njit(cache=True)
def _recompute(sums, mins, s, parent_pos, c0):
    """Parent = pairwise sum / min of its eight children.

    ``parent_pos``: position of the parent in group ``s``'s row; ``c0``: position
    of its first child (eight contiguous entries, one cache line). O(8).

    Pairwise order ``((0+1)+(2+3))+((4+5)+(6+7))`` has a dependency chain of 3
    adds instead of 7, which made propagation ~2x faster; taking the group's
    1-D row first lets numba index without the 2-D stride arithmetic.
    """
    r = sums[s]
    m = mins[s]
    r[parent_pos] = ((r[c0] + r[c0 + 1]) + (r[c0 + 2] + r[c0 + 3])) + (
        (r[c0 + 4] + r[c0 + 5]) + (r[c0 + 6] + r[c0 + 7])
    )
    m[parent_pos] = min(
        min(min(m[c0], m[c0 + 1]), min(m[c0 + 2], m[c0 + 3])), min(min(m[c0 + 4], m[c0 + 5]), min(m[c0 + 6], m[c0 + 7]))
    )


@njit(cache=True)
def _recompute_bottom(sums, mins, s, parent_pos, c0):
    """As :func:`_recompute` for a parent of leaves: its min is the smallest
    positive leaf (a zero leaf is never drawn, so it must not bound the
    largest IS weight; all zero gives +inf). O(8).
    """
    r = sums[s]
    r[parent_pos] = ((r[c0] + r[c0 + 1]) + (r[c0 + 2] + r[c0 + 3])) + (
        (r[c0 + 4] + r[c0 + 5]) + (r[c0 + 6] + r[c0 + 7])
    )
    low = np.inf
    for c in range(FANOUT):
        v = r[c0 + c]
        low = v if (v > 0.0 and v < low) else low
    mins[s, parent_pos] = low


@njit(cache=True)
def propagate(sums, mins, offsets, depth, groups, leaves, n):
    """Recompute every ancestor of ``leaves[:n]`` from its children.

    ``groups``/``leaves`` int64 [>= n]; a negative leaf is skipped. Works one
    level at a time for all leaves together, so shared ancestors and duplicate
    leaves are simply recomputed (idempotent) and the independent loads of the
    different leaves overlap in the memory system. A level with fewer nodes
    per group than half the updates per group is recomputed whole instead
    (a dense, vectorisable pass beats n scattered recomputes of the same few
    nodes). O(n * depth * 8).
    """
    num_groups = sums.shape[0]
    per_group = n // num_groups
    for level in range(depth - 1, -1, -1):
        shift = _LOG_FANOUT * (depth - level)
        child_off = offsets[level + 1]
        parent_off = offsets[level]
        width = FANOUT**level
        bottom = level == depth - 1
        if 2 * width <= per_group:
            for s in range(num_groups):
                for node in range(width):
                    if bottom:
                        _recompute_bottom(sums, mins, s, parent_off + node, child_off + (node << _LOG_FANOUT))
                    else:
                        _recompute(sums, mins, s, parent_off + node, child_off + (node << _LOG_FANOUT))
            continue
        for k in range(n):
            leaf = leaves[k]
            if leaf < 0:
                continue
            node = leaf >> shift
            if bottom:
                _recompute_bottom(sums, mins, groups[k], parent_off + node, child_off + (node << _LOG_FANOUT))
            else:
                _recompute(sums, mins, groups[k], parent_off + node, child_off + (node << _LOG_FANOUT))


@njit(cache=True)
def set_leaves(sums, mins, offsets, depth, groups, leaves, values):
    """Set leaves ``leaves`` of groups ``groups`` to ``values`` and propagate.

    int64 [N], int64 [N], float64 [N]; later entries win on duplicates.
    O(N * depth * 8).
    """
    n = leaves.shape[0]
    for k in range(n):
        set_leaf(sums, mins, offsets, depth, groups[k], leaves[k], values[k])
    propagate(sums, mins, offsets, depth, groups, leaves, n)


@njit(cache=True)
def prefix_before(sums, offsets, depth, s, leaf):
    """Sum of group ``s``'s leaves before ``leaf``: the left siblings of the leaf and of each ancestor,
    level by level from the root. O(8 depth)."""
    acc = 0.0
    for level in range(1, depth + 1):
        node = leaf >> (_LOG_FANOUT * (depth - level))
        base = offsets[level]
        for sib in range(node & ~(FANOUT - 1), node):
            acc += sums[s, base + sib]
    return acc


@njit(cache=True)
def walk(sums, offsets, depth, targets, nodes):
    """Find, for each prefix-sum target, the leaf whose cumulative range holds it.

    ``targets`` float64 [S, B] in ``[0, total_s)`` (consumed: left holding the
    offset inside the chosen leaf); ``nodes`` int64 [S, B] output leaf indices.
    Returns a dummy sum of the touched values (keeps the touch pass alive).
    O(S B depth 8).

    Speed: all ``S * B`` walks advance one level at a time. Each level first
    loads the children line of every walk with nothing depending on it (a
    "touch" pass), so the cache misses of different walks overlap instead of
    each waiting behind a mispredicted, load-dependent branch; the child is
    then chosen without data-dependent branches, from lines now in cache.

    Round-off guard: the chosen child is the first whose running prefix
    exceeds the target, which is always a child with a positive sum. When the
    target is not below the prefix of all children (round-off can put it a
    hair past the end), the walk enters the last positive child instead, so it
    never ends on a zero-priority leaf as long as the root is positive.
    """
    num_groups, b = targets.shape
    touch = 0.0
    first = 0
    if depth >= 3:
        # The first two steps all land among the 64 level-2 nodes: search
        # their running prefix directly (64 independent compares, which
        # vectorise) instead of two dependent 8-way scans per walk.
        first = 2
        off2 = offsets[2]
        prefix = np.empty(_TOP, dtype=np.float64)
        for s in range(num_groups):
            r = sums[s]
            nd = nodes[s]
            tg = targets[s]
            acc = 0.0
            for j in range(_TOP):
                acc += r[off2 + j]
                prefix[j] = acc
            for k in range(b):
                t = tg[k]
                count = 0
                for j in range(_TOP):
                    count += prefix[j] <= t
                if count == _TOP or r[off2 + count] <= 0.0:
                    count = _TOP - 1
                    while count > 0 and not r[off2 + count] > 0.0:
                        count -= 1
                    t = r[off2 + count]
                elif count > 0:
                    t -= prefix[count - 1]
                nd[k] = count
                tg[k] = t
    else:
        for s in range(num_groups):
            nd = nodes[s]
            for k in range(b):
                nd[k] = 0
    for level in range(first, depth):
        off = offsets[level + 1]
        for s in range(num_groups):
            # 1-D views of the group's rows: numba then skips the 2-D stride
            # arithmetic on every access (~20% faster walks).
            r = sums[s]
            nd = nodes[s]
            tg = targets[s]
            if level >= 2:  # the top two levels (73 nodes) stay in L1 anyway
                for k in range(b):
                    touch += r[off + (nd[k] << _LOG_FANOUT)]
            for k in range(b):
                t = tg[k]
                c0 = off + (nd[k] << _LOG_FANOUT)
                # Branch-free: count the children whose running prefix is <= t.
                # The first child whose prefix exceeds t has a positive sum.
                cum = 0.0
                below = 0.0
                count = 0
                for c in range(FANOUT):
                    cum += r[c0 + c]
                    le = cum <= t
                    count += le
                    below = cum if le else below
                if count == FANOUT or r[c0 + count] <= 0.0:
                    # Target at or past the end (round-off): last positive child.
                    count = FANOUT - 1
                    while count > 0 and not r[c0 + count] > 0.0:
                        count -= 1
                    t = r[c0 + count]
                else:
                    t -= below
                nd[k] = (nd[k] << _LOG_FANOUT) + count
                tg[k] = t
    return touch


class SumTree:
    """``S`` sum trees (+ min trees) over ``capacity`` leaves each; float64.

    A thin holder for the arrays; the kernels above do the work.
    Memory: ``2 * S * 8 * (8/7) * 8**depth`` bytes (16-33 MB for a million).
    """

    def __init__(self, num_groups: int, capacity: int) -> None:
        self.depth, self.offsets = tree_layout(capacity)
        self.capacity = int(capacity)
        self.num_groups = int(num_groups)
        size = int(self.offsets[-1])
        self.sums = aligned_full((num_groups, size), 0.0, np.float64)
        self.mins = aligned_full((num_groups, size), np.inf, np.float64)

    def total(self) -> np.ndarray:
        """float64 [S]: sum of all leaves of each group."""
        return self.sums[:, 0].copy()

    def min(self) -> np.ndarray:
        """float64 [S]: smallest positive leaf of each group (inf if none)."""
        return self.mins[:, 0].copy()

    def leaves(self, s: int) -> np.ndarray:
        """float64 [capacity]: the leaf values of group ``s`` (a view)."""
        start = int(self.offsets[self.depth])
        return self.sums[s, start : start + self.capacity]

    def set(self, groups: np.ndarray, leaves: np.ndarray, values: np.ndarray) -> None:
        """Set and propagate; values must be finite and >= 0 (checked)."""
        values = np.ascontiguousarray(values, dtype=np.float64)
        if not np.all(np.isfinite(values)) or np.any(values < 0):
            raise ValueError("sum tree values must be finite and >= 0")
        leaves = np.ascontiguousarray(leaves, dtype=np.int64)
        if np.any(leaves < 0) or np.any(leaves >= self.capacity):
            raise ValueError(f"leaf index out of range [0, {self.capacity})")
        set_leaves(
            self.sums, self.mins, self.offsets, self.depth, np.ascontiguousarray(groups, dtype=np.int64), leaves, values
        )

    def find(self, targets: np.ndarray) -> np.ndarray:
        """Leaf indices int64 [S, B] for prefix-sum targets float64 [S, B]."""
        t = np.array(targets, dtype=np.float64, order="C", copy=True)
        nodes = np.empty(t.shape, dtype=np.int64)
        walk(self.sums, self.offsets, self.depth, t, nodes)
        return nodes
