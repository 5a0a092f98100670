"""PER: sampling distribution, IS weights, annealing, stale updates, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chisquare

from perdpp import samplers


def make_filled(capacity, n, seed=0, **params):
    buf = samplers.make("per", capacity, (2,), seed=seed, **params)
    rng = np.random.default_rng(seed)
    buf.add(rng.normal(size=(n, 2)), np.arange(n) % 3, rng.normal(size=n), rng.normal(size=(n, 2)), np.zeros(n, bool))
    return buf


def set_td(buf, td):
    n = len(td)
    assert buf.update_priorities(np.arange(n), np.asarray(td, dtype=np.float64)) == n


def test_new_items_get_max_priority_and_stored_priority_formula():
    buf = make_filled(10, 4, alpha=0.5, eps=0.01)
    tree = buf.sampler.tree
    np.testing.assert_array_equal(tree.leaves(0)[:4], 1.0)  # initial max priority 1
    set_td(buf, [3.0, 0.0, 1.0, 0.5])
    np.testing.assert_allclose(tree.leaves(0)[:4], (np.array([3.0, 0.0, 1.0, 0.5]) + 0.01) ** 0.5)
    buf.add(np.zeros(2), 0, 0.0, np.zeros(2), False)
    assert tree.leaves(0)[4] == pytest.approx(3.01**0.5)  # running max
    assert buf.stats()["max_priority"] == pytest.approx(3.01**0.5)


@pytest.mark.parametrize("batch", [1, 7])
def test_sampled_frequencies_match_priorities_chi_square(batch):
    capacity = 10  # not a power of the fan-out
    buf = make_filled(capacity, capacity, seed=3, alpha=0.7, eps=1e-6)
    td = np.array([0.1, 2.0, 0.5, 0.0, 1.0, 3.0, 0.2, 0.7, 1.5, 0.05])
    set_td(buf, td)
    p = (td + 1e-6) ** 0.7
    counts = np.zeros(capacity)
    draws = 0
    while draws < 40_000:
        b = buf.sample(batch)
        np.add.at(counts, b.indices, 1)
        draws += batch
    expected = p / p.sum() * draws
    assert chisquare(counts, expected).pvalue > 1e-3


def test_is_weight_formula_buffer_and_batch_norm():
    for norm in ("buffer", "batch"):
        buf = make_filled(50, 37, seed=1, alpha=0.6, beta0=0.4, weight_norm=norm)
        td = np.random.default_rng(2).exponential(size=37)
        set_td(buf, td)
        b = buf.sample(16)
        p = (td + 1e-6) ** 0.6
        prob = p / p.sum()
        n = 37
        w = (n * prob[b.indices]) ** -0.4
        max_w = (n * prob.min()) ** -0.4 if norm == "buffer" else w.max()
        np.testing.assert_allclose(b.weights, w / max_w, rtol=1e-6)
        assert b.weights.dtype == np.float32 and np.all(b.weights <= 1.0 + 1e-7)


def test_beta_anneals_linearly_to_one():
    buf = make_filled(20, 20, beta0=0.2, beta_steps=4)
    betas = []
    for _ in range(7):
        buf.sample(2)
        betas.append(buf.stats()["beta"])
    np.testing.assert_allclose(betas, [0.2, 0.4, 0.6, 0.8, 1.0, 1.0, 1.0])


def test_stale_updates_are_ignored():
    buf = make_filled(4, 4, alpha=1.0, eps=0.0)
    b = buf.sample(4)
    # Overwrite slot of the oldest transition (ring is full: next write goes to slot 0).
    buf.add(np.zeros(2), 0, 0.0, np.zeros(2), False)
    applied = buf.update_priorities(b, np.full(4, 5.0))
    stale = int(np.sum(b.indices == 0))
    assert applied == 4 - stale
    leaves = buf.sampler.tree.leaves(0)
    assert leaves[0] == 1.0  # the new transition keeps the max priority, not the stale 5.0
    fresh = b.indices[b.indices != 0]
    np.testing.assert_array_equal(leaves[fresh], 5.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, -0.5])
def test_bad_td_rejected_and_nothing_changes(bad):
    buf = make_filled(8, 8)
    before = buf.sampler.tree.sums.copy()
    b = buf.sample(4)
    td = np.ones(4)
    td[2] = bad
    with pytest.raises(ValueError, match="td_errors"):
        buf.update_priorities(b, td)
    np.testing.assert_array_equal(buf.sampler.tree.sums, before)


def test_never_samples_empty_or_zero_priority_slots():
    buf = make_filled(1000, 5, alpha=1.0, eps=0.0)
    set_td(buf, [0.0, 1.0, 0.0, 1e-300, 0.0])
    for _ in range(200):
        b = buf.sample(32)
        assert set(b.indices.tolist()) <= {1, 3}
        # 1e-300 vs 1 makes the other weight 1e-120: correct, but 0 in float32.
        assert np.all(np.isfinite(b.weights)) and np.all((b.weights >= 0) & (b.weights <= 1))


def test_capacity_one():
    buf = samplers.make("per", 1, (2,), seed=0)
    with pytest.raises(ValueError, match="empty"):
        buf.sample(1)
    buf.add(np.ones(2), 1, 1.0, np.ones(2), True)
    buf.add(np.full(2, 2.0), 2, 2.0, np.full(2, 2.0), False)
    b = buf.sample(5)
    np.testing.assert_array_equal(b.indices, 0)
    np.testing.assert_array_equal(b.obs, 2.0)
    np.testing.assert_array_equal(b.weights, 1.0)
    assert buf.update_priorities(b, np.ones(5)) == 5
    assert len(buf) == 1


def test_zero_total_priority_is_a_clear_error():
    buf = make_filled(4, 4, eps=0.0)
    set_td(buf, [0.0] * 4)
    with pytest.raises(ValueError, match="zero total priority"):
        buf.sample(2)


def test_update_index_out_of_range():
    buf = make_filled(10, 3)
    with pytest.raises(ValueError, match="index"):
        buf.update_priorities(np.array([5]), np.ones(1))
