"""The numba HDBSCAN port against ``sklearn.cluster.HDBSCAN``, in the same process on the same machine.

Labels must be equal, ids included (not only up to renaming), to sklearn's with its edge
sort made stable (``sklearn_stable``): ties in the tree's edge weights decide labels, so
duplicate-heavy banks (identical Q-vectors before learning starts) are the cases that
matter most.
"""

from __future__ import annotations

import numpy as np
import pytest
import sklearn
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perdpp.agents.hdbscan import SKLEARN_VERSION, hdbscan_labels, hdbscan_labels_stack

from sklearn_stable import sklearn_labels

SETTINGS = settings(deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])


def check(x: np.ndarray, min_cluster_size: int, min_samples: int | None) -> None:
    ref = sklearn_labels(x, min_cluster_size, min_samples)
    got = hdbscan_labels(x, min_cluster_size, min_samples)
    np.testing.assert_array_equal(got, ref)


@st.composite
def params(draw: st.DrawFn, n: int) -> tuple[int, int | None]:
    """``(min_cluster_size, min_samples)`` that sklearn accepts for ``n`` points."""
    mcs = draw(st.integers(2, 12))
    if mcs > n or draw(st.booleans()):
        return mcs, draw(st.integers(1, n))
    return mcs, None


@st.composite
def random_banks(draw: st.DrawFn) -> tuple[np.ndarray, int, int | None]:
    n = draw(st.integers(2, 70))
    d = draw(st.integers(1, 8))
    seed = draw(st.integers(0, 2**32 - 1))
    x = np.random.default_rng(seed).normal(size=(n, d))
    return (x, *draw(params(n)))


@st.composite
def clustered_banks(draw: st.DrawFn) -> tuple[np.ndarray, int, int | None]:
    n = draw(st.integers(10, 120))
    d = draw(st.integers(1, 8))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    centres = rng.normal(size=(draw(st.integers(1, 6)), d)) * draw(st.sampled_from([3.0, 10.0, 100.0]))
    x = centres[rng.integers(0, centres.shape[0], n)] + rng.normal(size=(n, d)) * draw(st.sampled_from([0.01, 0.3]))
    return (x, *draw(params(n)))


@st.composite
def duplicate_banks(draw: st.DrawFn) -> tuple[np.ndarray, int, int | None]:
    """Few distinct rows, many copies (revisited states), values on a coarse grid (tied distances)."""
    n = draw(st.integers(2, 120))
    d = draw(st.integers(1, 8))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    distinct = rng.integers(-2, 3, size=(draw(st.integers(1, 8)), d)).astype(np.float64) * draw(
        st.sampled_from([1.0, 0.1, 0.37])
    )
    x = distinct[rng.integers(0, distinct.shape[0], n)]
    return (x, *draw(params(n)))


@SETTINGS
@given(random_banks())
def test_random_banks(case: tuple[np.ndarray, int, int | None]) -> None:
    check(*case)


@SETTINGS
@given(clustered_banks())
def test_well_clustered_banks(case: tuple[np.ndarray, int, int | None]) -> None:
    check(*case)


@SETTINGS
@given(duplicate_banks())
def test_duplicate_heavy_banks(case: tuple[np.ndarray, int, int | None]) -> None:
    check(*case)


@settings(deadline=None, max_examples=40)
@given(st.integers(2, 60), st.integers(1, 8), st.floats(-1e3, 1e3, allow_nan=False), st.data())
def test_all_points_equal(n: int, d: int, value: float, data: st.DataObject) -> None:
    """Every distance 0: sklearn's stabilities are NaN (inf - inf); the labels still agree."""
    check(np.full((n, d), value), *data.draw(params(n)))


@settings(deadline=None, max_examples=40)
@given(st.integers(2, 11), st.integers(1, 8), st.integers(0, 2**32 - 1), st.data())
def test_fewer_points_than_min_cluster_size(n: int, d: int, seed: int, data: st.DataObject) -> None:
    mcs = data.draw(st.integers(n + 1, 16))
    x = np.random.default_rng(seed).normal(size=(n, d))
    check(x, mcs, data.draw(st.integers(1, n)))


def test_memory_bank_sized_banks_of_q_vectors() -> None:
    """The training case: 256 float32 Q-vectors of 8 actions, most of them repeated, 10 seeds in one call."""
    rng = np.random.default_rng(0)
    banks = np.empty((10, 256, 8))
    for s in range(10):
        states = rng.normal(size=(int(rng.integers(3, 60)), 8)).astype(np.float32)
        banks[s] = states[rng.integers(0, states.shape[0], 256)]
    got = hdbscan_labels_stack(banks, 5)
    for s in range(10):
        np.testing.assert_array_equal(got[s], sklearn_labels(banks[s], 5, None))


def test_rejects_what_sklearn_rejects() -> None:
    with pytest.raises(ValueError, match="more than one sample"):
        hdbscan_labels(np.zeros((1, 2)), 5, 1)
    with pytest.raises(ValueError, match="min_samples"):
        hdbscan_labels(np.zeros((4, 2)), 5)  # min_samples defaults to min_cluster_size = 5 > 4 points
    with pytest.raises(ValueError, match="min_cluster_size"):
        hdbscan_labels(np.zeros((4, 2)), 1, 1)


def test_follows_the_installed_sklearn() -> None:
    """The port copies one release's code path; another release needs its _hdbscan sources re-read."""
    assert sklearn.__version__ == SKLEARN_VERSION, (
        f"agents.hdbscan follows scikit-learn {SKLEARN_VERSION}, installed is {sklearn.__version__}: compare "
        "sklearn/cluster/_hdbscan (_linkage.pyx, _tree.pyx, hdbscan.py) and update the port and SKLEARN_VERSION"
    )


@SETTINGS
@given(
    st.integers(8, 90),
    st.integers(1, 6),
    st.integers(1, 20),
    st.integers(0, 2**32 - 1),
    st.sampled_from(["normal", "duplicates", "grid"]),
    st.integers(1, 4),
)
def test_core_distances_updated_between_fits_equal_a_full_recompute(
    n: int, d: int, k: int, seed: int, kind: str, fits: int
) -> None:
    """A ring of points overwritten a few at a time, as the elastic bank is: the updated core distances
    equal those computed from nothing, bit for bit, ties and duplicates included."""
    from perdpp.agents.hdbscan import core_distances_stack, distance_rows, update_core_distances

    k = min(k, n)
    rng = np.random.default_rng(seed)

    def points(m: int) -> np.ndarray:
        if kind == "normal":
            return rng.normal(size=(m, d))
        if kind == "duplicates":
            return np.repeat(rng.normal(size=(1, d)), m, axis=0) if rng.random() < 0.5 else rng.normal(size=(m, d))
        return rng.integers(-1, 2, size=(m, d)).astype(np.float64)

    banks = np.stack([points(n) for _ in range(2)])
    dist = np.empty((2, n, n))
    for s in range(2):
        distance_rows(np.ascontiguousarray(banks[s].T), np.arange(n), dist[s])
    core = np.empty((2, n))
    core_distances_stack(dist, n, k, core)
    pos = 0
    for _ in range(fits):
        rows = np.unique((pos + np.arange(rng.integers(1, max(2, n // 3)))) % n)
        pos = int(rows[-1]) + 1
        old_cols = np.ascontiguousarray(dist[:, :, rows])
        for s in range(2):
            banks[s, rows] = points(len(rows)) if kind != "duplicates" else banks[s, rng.integers(0, n, len(rows))]
            distance_rows(np.ascontiguousarray(banks[s].T), rows, dist[s])
        update_core_distances(dist, n, k, core, rows, old_cols)
        full = np.empty((2, n))
        core_distances_stack(dist, n, k, full)
        np.testing.assert_array_equal(core, full)
