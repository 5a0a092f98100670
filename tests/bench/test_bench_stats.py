"""Interval estimates against values known in closed form or by construction."""

from __future__ import annotations

import numpy as np
import pytest

from perdpp.bench import stats


def test_iqm_of_known_array_matches_trimmed_mean() -> None:
    # 8 values: drop 2 from each end, mean of 3,4,5,6.
    assert stats.iqm([1, 2, 3, 4, 5, 6, 7, 100]) == pytest.approx(4.5)
    # 10 values: drop int(2.5)=2 from each end, as scipy.stats.trim_mean does.
    x = np.arange(10.0)
    assert stats.iqm(x) == pytest.approx(np.mean(x[2:8]))


def test_iqm_matches_scipy_trim_mean() -> None:
    scipy_stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(3)
    for n in (4, 5, 7, 10, 13):
        x = rng.normal(size=(n, 3))
        assert stats.iqm(x) == pytest.approx(scipy_stats.trim_mean(x, 0.25, axis=None))


def test_bootstrap_ci_covers_truth_at_about_nominal_rate() -> None:
    rng = np.random.default_rng(0)
    trials, covered = 200, 0
    for t in range(trials):
        sample = rng.normal(loc=2.0, scale=1.0, size=30)
        ci = stats.mean_ci(sample, reps=1000, seed=t)
        covered += ci.contains(2.0)
    # Percentile bootstrap at n=30 covers slightly under 95%; 200 trials give +-3%.
    assert 0.87 <= covered / trials <= 0.99


def test_iqm_ci_brackets_point_and_shrinks_with_runs() -> None:
    rng = np.random.default_rng(1)
    small = stats.iqm_ci(rng.normal(size=10), seed=0)
    large = stats.iqm_ci(rng.normal(size=400), seed=0)
    assert small.low <= small.point <= small.high
    assert (large.high - large.low) < (small.high - small.low)
    assert large.contains(0.0)


def test_constant_scores_give_degenerate_interval() -> None:
    ci = stats.iqm_ci([0.7] * 10)
    assert (ci.point, ci.low, ci.high) == pytest.approx((0.7, 0.7, 0.7))


def test_stratified_bootstrap_keeps_every_task() -> None:
    # Task 0 always 0, task 1 always 1: any replicate mixing only one task would
    # move the mean away from 0.5; a stratified one never does.
    scores = np.stack([np.zeros(6), np.ones(6)], axis=1)
    ci = stats.mean_ci(scores, reps=500)
    assert ci.low == pytest.approx(0.5) and ci.high == pytest.approx(0.5)


def test_probability_of_improvement_dominance_and_identity() -> None:
    better = np.linspace(0.6, 0.9, 10)
    worse = np.linspace(0.1, 0.4, 10)
    dom = stats.probability_of_improvement(better, worse, reps=500)
    assert (dom.point, dom.low, dom.high) == pytest.approx((1.0, 1.0, 1.0))
    rev = stats.probability_of_improvement(worse, better, reps=500)
    assert rev.point == pytest.approx(0.0) and rev.high == pytest.approx(0.0)
    same = stats.probability_of_improvement(better, better, reps=500)
    assert same.point == pytest.approx(0.5)
    assert same.low < 0.5 < same.high


def test_probability_of_improvement_known_value_and_ties() -> None:
    # x beats y in 3 of 4 pairs, ties count half: pairs (1,0)>,(1,1)=,(2,0)>,(2,1)>
    poi = stats.probability_of_improvement([1.0, 2.0], [0.0, 1.0], reps=200)
    assert poi.point == pytest.approx((1 + 0.5 + 1 + 1) / 4)


def test_probability_of_improvement_averages_tasks() -> None:
    x = np.array([[1.0, 0.0], [1.0, 0.0]])  # wins task 0, loses task 1
    y = np.array([[0.0, 1.0], [0.0, 1.0]])
    assert stats.probability_of_improvement(x, y, reps=100).point == pytest.approx(0.5)
    with pytest.raises(ValueError):
        stats.probability_of_improvement(np.zeros((3, 2)), np.zeros((3, 3)))


def test_performance_profile_known_fractions() -> None:
    scores = np.array([0.1, 0.2, 0.3, 0.4])
    prof = stats.performance_profile(scores, [0.0, 0.25, 0.5], reps=300)
    assert prof.fraction == pytest.approx([1.0, 0.5, 0.0])
    for lo, p, hi in zip(prof.low, prof.fraction, prof.high):
        assert lo <= p <= hi


def test_normalise_and_aggregate_iqm() -> None:
    a = np.array([0.2, 0.4, 0.6, 0.8])
    b = np.array([10.0, 20.0, 30.0, 40.0])
    normed = stats.normalise(np.stack([a, b], axis=1), [0.0, 0.0], [1.0, 40.0])
    assert normed[:, 1] == pytest.approx(b / 40.0)
    agg = stats.aggregate_iqm([a, b], [0.0, 0.0], [1.0, 40.0], reps=500)
    assert agg.point == pytest.approx(stats.iqm(normed))
    ragged = stats.aggregate_iqm([a, b[:3]], [0.0, 0.0], [1.0, 40.0], reps=500)
    assert ragged.low <= ragged.point <= ragged.high
    assert stats.normalise([[1.0]], 1.0, 1.0)[0, 0] == 0.0


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_scores = st.lists(
    st.floats(min_value=0.0, max_value=1.0, allow_nan=False, allow_subnormal=False), min_size=1, max_size=12
)


@settings(max_examples=60, deadline=None)
@given(_scores)
def test_iqm_lies_between_min_and_max(x: list[float]) -> None:
    assert min(x) - 1e-12 <= stats.iqm(x) <= max(x) + 1e-12


@settings(max_examples=40, deadline=None)
@given(_scores, _scores)
def test_probability_of_improvement_is_antisymmetric(x: list[float], y: list[float]) -> None:
    a = stats.probability_of_improvement(x, y, reps=50).point
    b = stats.probability_of_improvement(y, x, reps=50).point
    assert a + b == pytest.approx(1.0)
    assert 0.0 <= a <= 1.0
