"""``samplers.bounded_integers``: the same draws as ``Generator.integers`` and the same generator state after."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp.samplers.bounded_integers import BoundedIntegers, integers_below

# Ranges where Lemire's rejection is common (2**31 + 1: about half of the draws), rare, absent
# (a power of two), trivial (1), and past the 32-bit path (NumPy's own call).
HIGHS = [1, 2, 3, 7, 100, 2**16, 50_000, 2**31 + 1, 3 * 2**30, 2**32 - 1, 2**32, 2**40 + 3]


@settings(deadline=None, max_examples=200)
@given(
    seeds=st.lists(st.integers(0, 2**63), min_size=1, max_size=5),
    count=st.integers(0, 70),
    highs=st.lists(st.sampled_from(HIGHS) | st.integers(1, 2**33), min_size=5, max_size=5),
)
def test_rows_equal_numpy_integers_and_leave_the_same_state(seeds, count, highs) -> None:
    ours = [np.random.default_rng(s) for s in seeds]
    numpys = [np.random.default_rng(s) for s in seeds]
    hi = np.array(highs[: len(seeds)], dtype=np.int64)
    got = integers_below(ours, hi, count)
    for s, rng in enumerate(numpys):
        assert np.array_equal(got[s], rng.integers(0, int(hi[s]), size=count))
    for a, b in zip(ours, numpys):  # the streams go on identically
        assert a.bit_generator.state == b.bit_generator.state
        assert a.random() == b.random()


def test_a_long_run_of_rejections_draws_more_raw_outputs() -> None:
    """At 2**31 + 1 about half of the 32-bit values are rejected: many extra raw outputs per row."""
    a, b = np.random.default_rng(11), np.random.default_rng(11)
    for _ in range(50):
        got = integers_below([a], np.array([2**31 + 1]), 33)
        assert np.array_equal(got[0], b.integers(0, 2**31 + 1, size=33))
    assert a.bit_generator.state == b.bit_generator.state


@pytest.mark.parametrize("high", [1, 5, 2**31 + 1])
def test_an_out_array_is_filled_in_place(high: int) -> None:
    out = np.full((2, 8), -1, dtype=np.int64)
    draws = BoundedIntegers([np.random.default_rng(0), np.random.default_rng(1)])
    assert draws.draw(np.array([high, high]), 8, out=out) is out
    assert np.array_equal(out[1], np.random.default_rng(1).integers(0, high, size=8))


@settings(deadline=None, max_examples=60)
@given(
    seed=st.integers(0, 2**63),
    calls=st.lists(
        st.tuples(
            st.sampled_from(["ours", "integers32", "random", "integers"]), st.integers(0, 9), st.sampled_from(HIGHS)
        ),
        min_size=1,
        max_size=12,
    ),
)
def test_interleaved_with_other_draws_the_stream_is_numpys(seed, calls) -> None:
    """The kept 32-bit half crosses calls: odd counts, then 32-bit draws of NumPy's own (which take that half)."""
    a, b = np.random.default_rng(seed), np.random.default_rng(seed)
    draws = BoundedIntegers([a])
    for kind, count, high in calls:
        if kind == "ours":
            assert np.array_equal(draws.draw(np.array([high]), count)[0], b.integers(0, high, size=count))
        elif kind == "integers32":
            assert np.array_equal(
                a.integers(0, 1000, size=count, dtype=np.int32), b.integers(0, 1000, size=count, dtype=np.int32)
            )
        elif kind == "random":
            assert np.array_equal(a.random(count), b.random(count))
        else:
            assert np.array_equal(a.integers(0, high, size=count), b.integers(0, high, size=count))
    assert a.bit_generator.state == b.bit_generator.state


def test_a_generator_without_a_pcg64_state_view_is_served_by_numpy() -> None:
    a, b = np.random.Generator(np.random.MT19937(3)), np.random.Generator(np.random.MT19937(3))
    draws = BoundedIntegers([a])
    assert np.array_equal(draws.draw(np.array([77]), 9)[0], b.integers(0, 77, size=9))
    assert a.bit_generator.state["state"]["pos"] == b.bit_generator.state["state"]["pos"]


@settings(deadline=None, max_examples=60)
@given(
    seeds=st.lists(st.integers(0, 2**63), min_size=1, max_size=6),
    counts=st.lists(st.integers(0, 40), min_size=1, max_size=8),
    high=st.sampled_from([2, 3, 50_000, 2**31 + 1, 2**32 - 1]),
)
def test_repeated_batched_calls_follow_numpy_across_the_kept_halves(seeds, counts, high) -> None:
    ours = [np.random.default_rng(s) for s in seeds]
    numpys = [np.random.default_rng(s) for s in seeds]
    draws = BoundedIntegers(ours)
    highs = np.full(len(seeds), high, dtype=np.int64)
    for count in counts:
        got = draws.draw(highs, count)
        for s, rng in enumerate(numpys):
            assert np.array_equal(got[s], rng.integers(0, high, size=count))
    for a, b in zip(ours, numpys):
        assert a.bit_generator.state == b.bit_generator.state
