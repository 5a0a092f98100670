"""The sum/min tree against a naive numpy reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp.samplers.sum_tree import FANOUT, SumTree, tree_layout


def check_invariants(tree: SumTree) -> None:
    """Every internal node equals the sum (and min) of its eight children, exactly."""
    for level in range(tree.depth):
        parents = tree.sums[:, tree.offsets[level] : tree.offsets[level] + FANOUT**level]
        children = tree.sums[:, tree.offsets[level + 1] : tree.offsets[level + 1] + FANOUT ** (level + 1)]
        c = children.reshape(tree.num_groups, -1, FANOUT)
        # Same pairwise order as the kernel, so equality is exact.
        total = ((c[..., 0] + c[..., 1]) + (c[..., 2] + c[..., 3])) + (
            (c[..., 4] + c[..., 5]) + (c[..., 6] + c[..., 7])
        )
        np.testing.assert_array_equal(parents, total)
        pmins = tree.mins[:, tree.offsets[level] : tree.offsets[level] + FANOUT**level]
        if level == tree.depth - 1:  # parents of leaves: smallest positive leaf
            cmins = np.where(children > 0, children, np.inf)
        else:
            cmins = tree.mins[:, tree.offsets[level + 1] : tree.offsets[level + 1] + FANOUT ** (level + 1)]
        np.testing.assert_array_equal(pmins, cmins.reshape(tree.num_groups, -1, FANOUT).min(axis=2))


def reference_find(leaves: np.ndarray, target: float) -> int:
    return int(np.searchsorted(np.cumsum(leaves), target, side="right"))


@pytest.mark.parametrize("capacity", [1, 2, 7, 8, 9, 63, 64, 65, 100, 513, 1000])
def test_layout_and_random_updates_match_reference(capacity):
    rng = np.random.default_rng(capacity)
    groups = 3
    tree = SumTree(groups, capacity)
    assert FANOUT**tree.depth >= capacity
    ref = np.zeros((groups, capacity))
    for _ in range(30):
        n = int(rng.integers(1, 2 * capacity + 2))
        g = rng.integers(0, groups, n)
        leaf = rng.integers(0, capacity, n)
        val = rng.exponential(size=n) * (rng.random(n) < 0.8)  # some exact zeros
        tree.set(g, leaf, val)
        for a, b, v in zip(g, leaf, val):  # later duplicates win
            ref[a, b] = v
        for s in range(groups):
            np.testing.assert_array_equal(tree.leaves(s), ref[s])
        np.testing.assert_allclose(tree.total(), ref.sum(axis=1), rtol=1e-12, atol=0)
        positive = np.where(ref > 0, ref, np.inf).min(axis=1)
        np.testing.assert_array_equal(tree.min(), positive)
    check_invariants(tree)


@pytest.mark.parametrize("capacity", [1, 5, 64, 333, 4096 + 3])
def test_find_matches_cumsum_and_never_hits_zero_leaf(capacity):
    rng = np.random.default_rng(7)
    tree = SumTree(2, capacity)
    vals = rng.exponential(size=(2, capacity)) * (rng.random((2, capacity)) < 0.5)
    vals[:, -1] = 0.0  # trailing zero leaves are where round-off walks used to land
    vals[:, 0] = 1.0
    for s in range(2):
        tree.set(np.full(capacity, s), np.arange(capacity), vals[s])
    total = tree.total()
    u = rng.random((2, 200))
    targets = u * total[:, None]
    # Edge targets: exactly 0, exactly the total, and just above it (round-off).
    targets[:, 0] = 0.0
    targets[:, 1] = total
    targets[:, 2] = np.nextafter(total, np.inf)
    found = tree.find(targets)
    for s in range(2):
        assert np.all(vals[s, found[s]] > 0), "walked onto a zero-priority leaf"
        cum = np.cumsum(vals[s])
        for k in range(3, targets.shape[1]):
            t = targets[s, k]
            if np.min(np.abs(cum - t)) > 1e-9 * total[s]:  # not at a boundary
                assert found[s, k] == reference_find(vals[s], t)
        last_positive = int(np.flatnonzero(vals[s] > 0)[-1])
        assert found[s, 1] == last_positive and found[s, 2] == last_positive


def test_layout_offsets():
    depth, offsets = tree_layout(1)
    assert depth == 1 and list(offsets) == [0, 8, 16]
    depth, offsets = tree_layout(10**6)
    assert depth == 7 and all(o % FANOUT == 0 for o in offsets)
    with pytest.raises(ValueError):
        tree_layout(0)


def test_set_rejects_bad_values():
    tree = SumTree(1, 10)
    for bad in (np.nan, np.inf, -1.0):
        with pytest.raises(ValueError):
            tree.set(np.zeros(1, np.int64), np.zeros(1, np.int64), np.array([bad]))
    with pytest.raises(ValueError):
        tree.set(np.zeros(1, np.int64), np.array([10]), np.array([1.0]))


@settings(deadline=None, max_examples=40)
@given(
    capacity=st.integers(1, 300),
    ops=st.lists(st.tuples(st.integers(0, 10**6), st.floats(0, 1e6, allow_nan=False)), min_size=1, max_size=60),
)
def test_hypothesis_tree_matches_reference(capacity, ops):
    tree = SumTree(1, capacity)
    ref = np.zeros(capacity)
    leaves = np.array([i % capacity for i, _ in ops], dtype=np.int64)
    vals = np.array([v for _, v in ops])
    tree.set(np.zeros(len(ops), np.int64), leaves, vals)
    for i, v in zip(leaves, vals):
        ref[i] = v
    np.testing.assert_array_equal(tree.leaves(0), ref)
    np.testing.assert_allclose(tree.total()[0], ref.sum(), rtol=1e-12)
    check_invariants(tree)
    if ref.sum() > 0:
        t = np.linspace(0, ref.sum(), 17)[None]
        assert np.all(ref[tree.find(t)[0]] > 0)
