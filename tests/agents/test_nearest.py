"""The nearest-fitted-point kernel against a plain numpy reference of its order (bit for bit) and against torch."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perdpp.agents.nearest import nearest_labels, nearest_labels_torch

SETTINGS = settings(deadline=None, max_examples=120, suppress_health_check=[HealthCheck.too_slow])


def _reference(queries: np.ndarray, points: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Squared distances added feature by feature in float32 (numpy's elementwise ops round as IEEE), the first
    minimum (a NaN distance counting as the smallest, as ``torch.argmin``)."""
    d2 = np.zeros((queries.shape[0], queries.shape[1], points.shape[1]), np.float32)
    for c in range(points.shape[2]):
        u = queries[:, :, None, c] - points[:, None, :, c]
        d2 = d2 + u * u
    index = np.where(np.isnan(d2).any(axis=2), np.isnan(d2).argmax(axis=2), d2.argmin(axis=2))
    return np.take_along_axis(labels, index, axis=1), index


def _pair(queries: np.ndarray, points: np.ndarray, labels: np.ndarray) -> None:
    q, p, lab = torch.from_numpy(queries), torch.from_numpy(points), torch.from_numpy(labels)
    got_label, got_index = nearest_labels(q, p, lab)
    ref_label, ref_index = _reference(queries, points, labels)
    np.testing.assert_array_equal(got_index, ref_index)
    np.testing.assert_array_equal(got_label, ref_label)


@st.composite
def banks(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seeds x queries x points of a width the kernel handles, random, duplicate-heavy or near-tied."""
    s = draw(st.integers(1, 4))
    nq = draw(st.integers(1, 3))
    n = draw(st.integers(1, 40))
    d = draw(st.sampled_from([1, 2, 3, 5, 8, 13, 16, 24, 32, 64, 96, 128]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    kind = draw(st.sampled_from(["random", "duplicates", "grid", "scaled"]))
    if kind == "random":
        pts = rng.standard_normal((s, n, d))
    elif kind == "duplicates":  # few distinct vectors, many copies (banks before learning starts)
        base = rng.standard_normal((s, 3, d))
        pts = base[:, rng.integers(0, 3, n)]
    elif kind == "grid":  # small integers: many exactly tied distances
        pts = rng.integers(-2, 3, (s, n, d)).astype(np.float64)
    else:  # wide magnitude range: rounding of the sums matters
        pts = rng.standard_normal((s, n, d)) * 10.0 ** rng.integers(-6, 6, (s, n, 1))
    pts = pts.astype(np.float32)
    pick = rng.integers(0, n, (s, nq))
    queries = np.take_along_axis(pts, pick[:, :, None], axis=1).copy()
    queries += (rng.standard_normal(queries.shape) * draw(st.sampled_from([0.0, 1e-7, 1e-3, 1.0]))).astype(np.float32)
    labels = rng.integers(-1, 4, (s, n)).astype(np.int64)
    return queries, np.ascontiguousarray(pts), labels


@SETTINGS
@given(banks())
def test_kernel_equals_the_reference(case: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    _pair(*case)


@pytest.mark.parametrize("d", [8, 64])
def test_kernel_equals_the_reference_at_training_sizes(d: int) -> None:
    # The elastic bank: S = 10 seeds, 2 queries each, 256 points of 8 Q-values or 64 hidden features.
    rng = np.random.default_rng(d)
    for _ in range(20):
        pts = rng.standard_normal((10, 256, d)).astype(np.float32)
        queries = rng.standard_normal((10, 2, d)).astype(np.float32)
        _pair(queries, pts, rng.integers(-1, 9, (10, 256)).astype(np.int64))


def test_nan_distance_counts_as_smallest() -> None:
    pts = np.zeros((1, 4, 8), np.float32)
    pts[0, 1] = 5.0
    pts[0, 2, 3] = np.nan
    queries = np.full((1, 1, 8), 5.0, np.float32)
    _pair(queries, pts, np.arange(4, dtype=np.int64)[None])


def test_kernel_agrees_with_torch_where_no_two_distances_are_close() -> None:
    rng = np.random.default_rng(0)
    for d in (8, 48, 64):
        pts = rng.standard_normal((2, 30, d)).astype(np.float32)
        queries = rng.standard_normal((2, 2, d)).astype(np.float32)
        lab = rng.integers(-1, 3, (2, 30)).astype(np.int64)
        got = nearest_labels(torch.from_numpy(queries), torch.from_numpy(pts), torch.from_numpy(lab))
        ref = nearest_labels_torch(torch.from_numpy(queries), torch.from_numpy(pts), torch.from_numpy(lab))
        np.testing.assert_array_equal(got[1], ref[1])
