"""The grouped median pairwise distance against the full one, bit for bit (samplers.pair_median)."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from perdpp.samplers.pair_median import (
    _SELECT_SMALL,
    _select_weighted_pair,
    column_groups,
    median_pairwise_distance_dedup,
)

from feature_columns import candidates

greedy_map = importlib.import_module("perdpp.samplers.greedy_map")  # the module, not its greedy_map function
SETTINGS = settings(deadline=None, max_examples=200, suppress_health_check=[HealthCheck.too_slow])


def _dedup(xt: np.ndarray) -> float:
    k = xt.shape[1]
    n = max(min(k * (k - 1) // 2, 8192), 1)
    ints = [np.empty(n, np.int64) for _ in range(3)]
    return median_pairwise_distance_dedup(
        np.ascontiguousarray(xt),
        np.empty(n),
        *ints,
        np.empty(greedy_map.RADIX_HIST_SIZE, np.int64),
        np.empty(k, np.int64),
        np.empty(k, np.int64),
        np.empty(k, np.int64),
    )


def _same(a: float, b: float) -> bool:
    return np.float64(a).view(np.int64) == np.float64(b).view(np.int64)


@SETTINGS
@given(candidates())
def test_grouped_median_equals_full(xt: np.ndarray) -> None:
    assert _same(_dedup(xt), greedy_map.median_pairwise_distance_t(xt))


def test_grouped_way_taken_and_groups_exact() -> None:
    rng = np.random.default_rng(3)
    base = rng.standard_normal((9, 20))
    idx = rng.integers(0, 20, 128)
    xt = np.ascontiguousarray(base[:, idx])
    rep, weight, group = np.empty(128, np.int64), np.empty(128, np.int64), np.empty(128, np.int64)
    u = column_groups(xt, rep, weight, group)
    assert u == len(np.unique(idx))
    assert sorted(rep[:u].tolist()) == rep[:u].tolist()  # first member of each, in column order
    for a in range(u):
        members = np.flatnonzero((xt == xt[:, [rep[a]]]).all(axis=0))
        assert members[0] == rep[a] and len(members) == weight[a]
        assert np.all(group[members] == a)
    assert _same(_dedup(xt), greedy_map.median_pairwise_distance_t(xt))


def test_columns_equal_but_for_one_bit_are_distinct() -> None:
    xt = np.zeros((3, 4))
    xt[1, 1] = np.nextafter(0.0, 1.0)  # the smallest subnormal: a different column
    xt[2, 3] = -0.0  # another bit pattern of zero: a group of its own, at distance 0
    rep, weight = np.empty(4, np.int64), np.empty(4, np.int64)
    assert column_groups(xt, rep, weight, np.empty(4, np.int64)) == 3
    assert _same(_dedup(xt), greedy_map.median_pairwise_distance_t(xt))


def test_non_finite_features_take_the_full_way() -> None:
    xt = np.ones((2, 6))
    xt[0, 2] = np.inf
    rep, weight = np.empty(6, np.int64), np.empty(6, np.int64)
    assert column_groups(xt, rep, weight, np.empty(6, np.int64)) == -1


@pytest.mark.parametrize("seed", range(20))
def test_weighted_selection_equals_sorting_the_expanded_multiset(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 3 * _SELECT_SMALL if seed % 2 else 3000))
    v = rng.choice(np.r_[0.0, rng.exponential(size=40)], n) if seed % 3 == 0 else rng.exponential(size=n)
    v[rng.random(n) < 0.1] = 0.0
    w = rng.integers(1, 5, n)
    expanded = np.sort(np.repeat(v, w))
    zeros = int(w[v == 0].sum())
    pos = expanded[expanded > 0]
    if len(pos) == 0:
        return
    bits = v.view(np.int64)
    lo, hi = int(bits[bits > 0].min()), int(bits[bits > 0].max())
    for rank in {0, len(pos) // 2, len(pos) - 1}:
        a, b = _select_weighted_pair(
            v,
            w.astype(np.int64),
            n,
            rank,
            zeros,
            np.empty(n, np.int64),
            np.empty(n, np.int64),
            np.empty(greedy_map.RADIX_HIST_SIZE, np.int64),
            lo,
            hi,
        )
        assert a == pos[rank]
        assert b == (pos[rank + 1] if rank + 1 < len(pos) else np.inf)
