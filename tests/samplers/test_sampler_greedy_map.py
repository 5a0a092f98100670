"""greedy_map against a brute-force greedy that maximises log det directly."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from perdpp import samplers
from perdpp.samplers.features import transition_features
from perdpp.samplers.ieee_math import exp_nonpositive


def full_kernel(x, h, q):
    diff = x[:, None, :] - x[None, :, :]
    return q[:, None] * q[None, :] * np.exp(-np.sum(diff * diff, axis=2) / (2 * h * h))


def brute_force_greedy(x, m, h, q, eps):
    """Greedy MAP by explicit log det of every candidate extension (the oracle).

    Returns (indices, n_filled, ambiguous_from) where ambiguous_from is the first
    step whose decision is within round-off (a near tie, or a gain near eps),
    or None.
    """
    L = full_kernel(x, h, q)
    k = len(x)
    chosen: list[int] = []
    logdet_y = 0.0
    ambiguous = None
    for step in range(m):
        gains = np.full(k, -np.inf)
        for j in range(k):
            if j in chosen:
                continue
            sign, ld = np.linalg.slogdet(L[np.ix_(chosen + [j], chosen + [j])])
            gains[j] = np.exp(ld - logdet_y) if sign > 0 else 0.0
        best = int(np.argmax(gains))
        top2 = np.sort(gains)[-2:] if k - len(chosen) >= 2 else np.array([-np.inf, gains[best]])
        # Exact ties (equal features) are resolved identically (lowest index);
        # only a gap inside round-off makes the decision ambiguous.
        if ambiguous is None and (
            0 < top2[1] - top2[0] <= 1e-7 * max(top2[1], 1e-300) or abs(gains[best] - eps) <= max(1e-12, 0.5 * eps)
        ):
            ambiguous = step
        if gains[best] < eps:
            rest = [j for j in np.argsort(-q, kind="stable") if j not in chosen][: m - step]
            return chosen + [int(j) for j in rest], m - step, ambiguous
        chosen.append(best)
        logdet_y += np.log(gains[best])
    return chosen, 0, ambiguous


def test_matches_brute_force_on_random_cases():
    rng = np.random.default_rng(2018)
    checked = ambiguous_cases = 0
    for case in range(300):
        k = int(rng.integers(1, 65))
        d = int(rng.integers(1, 13))
        m = int(rng.integers(1, min(k, 12) + 1))
        x = rng.normal(size=(k, d)) * rng.uniform(0.2, 3.0)
        if case % 5 == 0:
            x[rng.integers(0, k, k // 3)] = x[0]  # duplicates
        q = rng.uniform(0.3, 1.5, size=k) if case % 2 else np.ones(k)
        h = float(rng.uniform(0.5, 2.0) * samplers.median_bandwidth(x))
        eps = 1e-6
        got, filled = samplers.greedy_map_stats(x, m, bandwidth=h, quality=None if case % 2 == 0 else q, eps=eps)
        want, want_filled, amb = brute_force_greedy(x, m, h, q, eps)
        assert len(set(got.tolist())) == m and got.dtype == np.int64
        upto = m if amb is None else amb
        assert got[:upto].tolist() == want[:upto], f"case {case}"
        if amb is None:
            assert filled == want_filled
            checked += 1
        else:
            ambiguous_cases += 1
    # Near ties inside the oracle's own round-off (e.g. two gains of 1 - 1e-17)
    # are compared only up to that step.
    assert ambiguous_cases < 20 and checked > 270


def test_all_duplicates_gives_m_distinct_filled_by_quality():
    x = np.ones((40, 5))
    q = np.linspace(1.0, 2.0, 40)[::-1].copy()
    q[10] = q[0]  # a tie: the lower index (0) goes first
    idx, filled = samplers.greedy_map_stats(x, 8, quality=q)
    assert len(set(idx.tolist())) == 8
    assert idx[0] == 0 and idx[1] == 10 and idx.tolist()[2:] == [1, 2, 3, 4, 5, 6]
    assert filled == 7
    idx, filled = samplers.greedy_map_stats(x, 40)
    assert sorted(idx.tolist()) == list(range(40)) and filled == 39


def test_ties_go_to_lowest_index_and_m_equals_k():
    x = np.array([[0.0], [5.0], [-5.0], [10.0]])
    idx = samplers.greedy_map(x, 4, bandwidth=1.0)
    assert idx.tolist()[0] == 0 and sorted(idx.tolist()) == [0, 1, 2, 3]


def test_median_bandwidth_default():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(30, 4))
    x[5] = x[6]  # a zero distance, excluded
    diff = x[:, None] - x[None, :]
    dist = np.sqrt((diff**2).sum(-1))[np.triu_indices(30, 1)]
    assert samplers.median_bandwidth(x) == pytest.approx(np.median(dist[dist > 0]), rel=1e-12)
    np.testing.assert_array_equal(
        samplers.greedy_map(x, 5), samplers.greedy_map(x, 5, bandwidth=np.median(dist[dist > 0]))
    )
    big = rng.normal(size=(500, 4))
    diff = big[:, None] - big[None, :]
    exact = np.median(np.sqrt((diff**2).sum(-1))[np.triu_indices(500, 1)])
    assert samplers.median_bandwidth(big) == pytest.approx(exact, rel=0.05)  # sampled pairs


def test_bad_arguments():
    x = np.zeros((4, 2))
    for m in (0, 5, 2.0):
        with pytest.raises(ValueError, match="m must"):
            samplers.greedy_map(x, m)
    with pytest.raises(ValueError, match="bandwidth"):
        samplers.greedy_map(x, 2, bandwidth=0.0)
    with pytest.raises(ValueError, match="quality"):
        samplers.greedy_map(x, 2, quality=np.array([1.0, -1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="NaN"):
        samplers.greedy_map(np.full((3, 2), np.nan), 2)


def test_exp_nonpositive_accuracy():
    x = -np.concatenate([np.linspace(0, 700, 200_001), np.random.default_rng(0).exponential(3, 10_000)])
    out = np.empty_like(x)
    exp_nonpositive(x, out)
    ref = np.exp(x)
    assert np.max(np.abs(out - ref) / ref) < 4e-16
    assert out[0] == 1.0


def test_transition_features_standardised():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(20, 2, 2)) * 10
    obs[:, 0, 0] = 3.0  # constant column -> zeros
    acts = np.array([0, 5] * 10)
    f = transition_features(obs, acts, rng.normal(size=20) * 500, obs + 1)
    assert f.shape == (20, 4 + 4 + 1 + 6)
    np.testing.assert_array_equal(f[:, 0], 0.0)
    used = np.abs(f).sum(0) > 0
    np.testing.assert_allclose(f[:, used].mean(0), 0, atol=1e-12)
    np.testing.assert_allclose(f[:, used].std(0), 1, rtol=1e-12)


@settings(deadline=None, max_examples=30)
@given(k=st.integers(1, 40), m_frac=st.floats(0.01, 1.0), seed=st.integers(0, 2**31), dup=st.booleans())
def test_hypothesis_exactly_m_distinct(k, m_frac, seed, dup):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(k, 3))
    if dup:
        x[:] = x[0]
    m = max(1, int(round(m_frac * k)))
    idx, filled = samplers.greedy_map_stats(x, m)
    assert len(set(idx.tolist())) == m and 0 <= filled < m + (1 if m == 0 else 0) + 1
    assert idx.min() >= 0 and idx.max() < k


@njit(cache=True)
def _naive_median_pairwise(xt):  # pragma: no cover - numba
    """Reference: every pair's distance by a scalar loop in feature order, rooted, zeros dropped, np.median."""
    d, k = xt.shape
    dist = np.empty(k * (k - 1) // 2)
    p = 0
    for i in range(k - 1):
        for j in range(i + 1, k):
            acc = 0.0
            for c in range(d):
                u = xt[c, j] - xt[c, i]
                acc += u * u
            dist[p] = np.sqrt(acc)
            p += 1
    pos = dist[dist > 0.0]
    if pos.shape[0] == 0:
        return 1.0
    return np.median(pos)


@settings(deadline=None, max_examples=200)
@given(st.integers(2, 128), st.integers(1, 21), st.integers(0, 2**32 - 1), st.sampled_from(["normal", "grid", "dups"]))
def test_median_bandwidth_bit_identical_to_naive(k: int, d: int, seed: int, kind: str) -> None:
    """The exact median (K <= 128) equals the rooted-and-sorted reference bit for bit, ties and duplicates included."""
    from perdpp.samplers.greedy_map import median_pairwise_distance_t

    rng = np.random.default_rng(seed)
    if kind == "normal":
        xt = rng.normal(size=(d, k))
    elif kind == "grid":
        xt = rng.integers(-2, 3, size=(d, k)).astype(np.float64) * 0.3
    else:
        xt = rng.normal(size=(d, 4))[:, rng.integers(0, 4, size=k)]  # four distinct candidates, repeated
    xt = np.ascontiguousarray(xt)
    assert median_pairwise_distance_t(xt) == _naive_median_pairwise(xt)


@settings(deadline=None, max_examples=300)
@given(
    st.integers(2, 9000),
    st.integers(0, 2**32 - 1),
    st.sampled_from(["spread", "ties", "zeros", "narrow", "one"]),
    st.floats(0.0, 1.0),
)
def test_radix_pair_selection_equals_sorting(n: int, seed: int, kind: str, where: float) -> None:
    """The rank-th and next order statistics of the positive entries, zeros skipped, equal np.sort's."""
    from perdpp.samplers.greedy_map import RADIX_HIST_SIZE, _select_positive_pair

    rng = np.random.default_rng(seed)
    if kind == "spread":
        v = rng.lognormal(0.0, 3.0, n)
    elif kind == "ties":
        v = rng.integers(1, 6, n) * 0.25
    elif kind == "zeros":
        v = np.where(rng.random(n) < 0.6, 0.0, rng.random(n))
    elif kind == "narrow":  # patterns that differ in the last bits only
        v = 1.0 + rng.integers(0, 64, n) * np.finfo(np.float64).eps
    else:
        v = np.full(n, 3.5)
    pos = np.sort(v[v > 0])
    if pos.shape[0] < 2:
        return
    rank = min(int(where * (pos.shape[0] - 1)), pos.shape[0] - 2)
    keys = v.view(np.int64)
    lo, hi = int(keys[v > 0].min()), int(keys.max())
    a, b = _select_positive_pair(
        v.copy(), n, rank, int((v == 0).sum()), np.empty(n, np.int64), np.empty(RADIX_HIST_SIZE, np.int64), lo, hi
    )
    assert (a, b) == (pos[rank], pos[rank + 1])
