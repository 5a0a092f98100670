"""Greedy MAP over groups of equal columns equals greedy MAP over every column, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perdpp.samplers.greedy_map import _kernel_row, _project, greedy_map_t, median_pairwise_distance_t
from perdpp.samplers.grouped_map import greedy_map_grouped_t
from perdpp.samplers.pair_median import column_groups, representatives

from feature_columns import candidates

SETTINGS = settings(deadline=None, max_examples=300, suppress_health_check=[HealthCheck.too_slow])


def _both(xt: np.ndarray, m: int, h: float, eps: float) -> tuple[np.ndarray, int, np.ndarray, int]:
    k = xt.shape[1]
    rep, weight, group = (np.empty(k, np.int64) for _ in range(3))
    u = column_groups(xt, rep, weight, group)
    assert u >= 1
    want = np.empty(m, np.int64)
    want_filled = greedy_map_t(xt, np.ones(k), m, h, eps, want)
    got = np.empty(m, np.int64)
    got_filled = greedy_map_grouped_t(representatives(xt, u, rep), weight, group, m, h, eps, got)
    return got, got_filled, want, want_filled


@SETTINGS
@given(candidates(), st.data())
def test_grouped_selection_equals_per_column(xt: np.ndarray, data: st.DataObject) -> None:
    k = xt.shape[1]
    m = data.draw(st.integers(1, k))
    h = data.draw(st.sampled_from([median_pairwise_distance_t(xt), 0.05, 1.0, 7.0]))
    eps = data.draw(st.sampled_from([1e-10, 0.0, 0.3]))
    got, got_filled, want, want_filled = _both(xt, m, h, eps)
    assert got.tolist() == want.tolist() and got_filled == want_filled


def test_a_group_keeps_its_members_after_one_is_selected() -> None:
    """Two distinct columns, each repeated: after both groups' first members, the rest come by the residue
    gains and the quality fill, in the per-column order."""
    base = np.array([[0.0, 1.0], [0.0, 2.0]])
    xt = np.ascontiguousarray(base[:, [0, 1, 0, 0, 1, 1, 0]])
    for m in range(1, 8):
        got, got_filled, want, want_filled = _both(xt, m, 1.0, 1e-10)
        assert got.tolist() == want.tolist() and got_filled == want_filled


@pytest.mark.parametrize("seed", range(30))
def test_kernel_values_do_not_depend_on_the_column_position(seed: int) -> None:
    """What the grouping relies on: a column's kernel row and projection values are the same wherever it sits."""
    rng = np.random.default_rng(seed)
    f, k = int(rng.integers(1, 40)), int(rng.integers(2, 130))
    xt = rng.standard_normal((f, k))
    xi = xt[:, int(rng.integers(0, k))].copy()
    scale = -1.0 / (2 * rng.uniform(0.1, 5.0) ** 2)
    sub = np.sort(rng.choice(k, size=int(rng.integers(1, k + 1)), replace=False))
    full, part = np.empty(k), np.empty(len(sub))
    _kernel_row(xt, xi, scale, full)
    _kernel_row(np.ascontiguousarray(xt[:, sub]), xi, scale, part)
    assert part.tobytes() == full[sub].tobytes()
    i = int(rng.integers(0, 33))
    cis, a = rng.standard_normal((max(i, 1), k)), rng.standard_normal(max(i, 1))
    r_full = rng.standard_normal(k)
    r_part = r_full[sub].copy()
    _project(cis, a, i, r_full)
    _project(np.ascontiguousarray(cis[:, sub]), a, i, r_part)
    assert r_part.tobytes() == r_full[sub].tobytes()
