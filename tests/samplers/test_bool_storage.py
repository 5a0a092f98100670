"""The bool observation layout: 0/1 observations stored as bytes read back exactly as float32 ones."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp import samplers
from perdpp.samplers.batch import Batch
from perdpp.samplers.features import slot_features_t, storage_features_t
from perdpp.samplers.storage import RingStorage, check_obs_dtype, slot_bytes, storage_bytes

NAMES = samplers.available()
OBS = (3, 2, 2)  # D = 12
ROUNDS = 4


def bits(n: int, seed: int, shape=OBS) -> tuple:
    """``n`` transitions whose observations are bool arrays (every element 0 or 1)."""
    rng = np.random.default_rng(seed)
    return (
        rng.random((n,) + shape) < 0.3,
        rng.integers(0, 5, n),
        rng.normal(size=n),
        rng.random((n,) + shape) < 0.3,
        rng.random(n) < 0.2,
        rng.integers(1, 4, n),
    )


def as_float(tr: tuple) -> tuple:
    obs, act, rew, nobs, term, steps = tr
    return obs.astype(np.float32), act, rew, nobs.astype(np.float32), term, steps


def td_fn(cand: Batch) -> np.ndarray:
    return np.abs(cand.rewards).astype(np.float64) + 0.05


def assert_same_batch(a: Batch, b: Batch, where: str) -> None:
    for f in dataclasses.fields(Batch):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert x.dtype == y.dtype and x.shape == y.shape, (where, f.name)
        assert x.tobytes() == y.tobytes(), (where, f.name)  # bit for bit, weights included


@pytest.mark.parametrize("name", NAMES)
def test_single_buffer_bool_equals_float32(name):
    f32 = samplers.make(name, 61, OBS, seed=4)
    b8 = samplers.make(name, 61, OBS, seed=4, obs_dtype=np.bool_)
    assert f32.obs_dtype == np.float32 and b8.obs_dtype == np.bool_
    tr = bits(90, 0)  # wraps the ring
    f32.add(*as_float(tr))
    b8.add(*tr)
    for r in range(ROUNDS):
        x = f32.sample(12, td_fn=td_fn)
        y = b8.sample(12, td_fn=td_fn)
        assert y.obs.dtype == np.float32 and y.obs.shape == (12,) + OBS
        assert_same_batch(x, y, f"{name} round {r}")
        td = np.abs(x.rewards) + 0.1 * (r + 1)
        assert f32.update_priorities(x, td) == b8.update_priorities(y, td)
        more = bits(7, 10 + r)
        f32.add(*as_float(more))
        b8.add(*more)
    assert f32.stats().keys() == b8.stats().keys()
    for key, value in f32.stats().items():
        np.testing.assert_array_equal(b8.stats()[key], value, err_msg=key)


@pytest.mark.parametrize("name", NAMES)
def test_grouped_bool_equals_float32(name):
    seeds = [3, 8, 9]
    f32 = samplers.make_group(name, 3, 40, OBS, seeds=seeds)
    b8 = samplers.make_group(name, 3, 40, OBS, seeds=seeds, obs_dtype="bool")
    tr = bits(100, 1)
    owner = np.random.default_rng(2).integers(0, 3, 100)
    owner[:3] = [0, 1, 2]
    for sl in (slice(0, 30), slice(30, 100)):  # uneven per-group adds
        f32.add(owner[sl], *[a[sl] for a in as_float(tr)])
        b8.add(owner[sl], *[a[sl] for a in tr])
    np.testing.assert_array_equal(f32.sizes(), b8.sizes())
    for r in range(ROUNDS):
        x = f32.sample(6, td_fn=td_fn)
        y = b8.sample(6, td_fn=td_fn)
        assert_same_batch(x, y, f"{name} round {r}")
        if f32.candidate_rows is not None:
            np.testing.assert_array_equal(f32.candidate_rows, b8.candidate_rows)
        td = np.abs(x.rewards).astype(np.float64) + 0.2
        assert f32.update_priorities(x, td) == b8.update_priorities(y, td)


def test_reads_agree_bit_for_bit():
    """gather, the DPP features, transition_rows and the diagnostics' reference scale, on both layouts."""
    from perdpp.agents.sampler_diagnostics import SamplerDiagnostics, reference_scale

    shape = (5, 5, 3)
    d = 75
    f32 = RingStorage(2, 50, shape)
    b8 = RingStorage(2, 50, shape, obs_dtype=np.bool_)
    obs, act, rew, nobs, term, steps = bits(80, 3, shape)
    groups = np.arange(80) % 2
    f32.add(groups, obs.astype(np.float32), act, rew, nobs.astype(np.float32), term, steps)
    b8.add(groups, obs, act, rew, nobs, term, steps)
    assert b8.obs_rec.dtype == np.uint8 and b8.rec.shape == (2, 50, 1) and b8.reward_col == 0
    assert f32.obs_rec is f32.rec and f32.reward_col == 2 * d
    idx = np.random.default_rng(0).integers(0, 40, (2, 16))
    assert_same_batch(f32.gather(idx), b8.gather(idx), "gather")
    for s in range(2):
        slots = np.unique(idx[s])
        want = storage_features_t(f32.rec, f32.meta, d, s, slots)
        got = slot_features_t(b8.obs_rec, b8.rec, b8.reward_col, b8.meta, d, s, slots)
        assert got.tobytes() == want.tobytes()
        rows = b8.transition_rows(s, 40)
        assert rows.dtype == np.float32 and rows.tobytes() == f32.transition_rows(s, 40).tobytes()
        for a, b in zip(
            reference_scale(f32.rec[s], f32.meta[s], d, 40, 5), reference_scale(rows, b8.meta[s], d, 40, 5)
        ):
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    diag_f, diag_b = SamplerDiagnostics(f32, 5, cells=False), SamplerDiagnostics(b8, 5, cells=False)
    diag_f._build_reference()
    diag_b._build_reference()
    for a, b in zip(diag_f.reference, diag_b.reference):
        for x, y in zip(a, b):
            assert np.asarray(x).tobytes() == np.asarray(y).tobytes()


@settings(deadline=None, max_examples=25)
@given(
    d=st.integers(1, 40),
    n=st.integers(1, 30),
    dtype=st.sampled_from([np.bool_, np.uint8, np.int8, np.int64, np.float16, np.float32, np.float64]),
    seed=st.integers(0, 2**32 - 1),
)
def test_any_01_dtype_reads_as_float32(d, n, dtype, seed):
    """0/1 in any integer, float or bool dtype is stored and read back as float32 stores it."""
    rng = np.random.default_rng(seed)
    o = (rng.random((n, d)) < 0.5).astype(dtype)
    no = (rng.random((n, d)) < 0.5).astype(dtype)
    rew, act = rng.normal(size=n), rng.integers(0, 3, n)
    groups, term, steps = np.zeros(n, np.int64), np.zeros(n, np.bool_), np.ones(n, np.int64)
    f32 = RingStorage(1, 16, (d,))
    b8 = RingStorage(1, 16, (d,), obs_dtype=bool)
    assert b8.row_width >= 2 * d and b8.obs_rec.shape == (1, 16, b8.row_width)
    f32.add(groups, o.astype(np.float32), act, rew, no.astype(np.float32), term, steps)
    b8.add(groups, b8.as_obs(o), act, rew, b8.as_obs(no), term, steps)
    idx = rng.integers(0, min(n, 16), (1, 8))
    assert_same_batch(f32.gather(idx), b8.gather(idx), str(dtype))
    np.testing.assert_array_equal(f32.meta, b8.meta)


def test_memory_is_about_a_quarter():
    for d in (400, 700):
        full, small = storage_bytes(10, 100_000, d), storage_bytes(10, 100_000, d, np.bool_)
        assert full == 10 * 100_000 * slot_bytes(d) and small == 10 * 100_000 * slot_bytes(d, bool)
        assert small / full < 0.27
    assert storage_bytes(10, 100_000, 700) == 5_664_000_000  # today's float32 layout: 4 * 1408 + 32 per slot
    assert storage_bytes(10, 100_000, 700, np.bool_) == 1_444_000_000  # 1408 + 4 + 32
    # The arrays really allocated (D = 700 as Freeway's 10 x 10 x 7).
    f32, b8 = RingStorage(2, 64, (10, 10, 7)), RingStorage(2, 64, (10, 10, 7), np.bool_)
    assert f32.nbytes == storage_bytes(2, 64, 700) == f32.rec.nbytes + f32.meta.nbytes
    assert b8.nbytes == storage_bytes(2, 64, 700, np.bool_) == b8.obs_rec.nbytes + b8.rec.nbytes + b8.meta.nbytes
    assert b8.nbytes / f32.nbytes < 0.26
    assert b8.obs_rec.nbytes * 4 == f32.rec.nbytes  # the observations themselves: exactly a quarter
    buf = samplers.make("uniform", 64, (10, 10, 7), obs_dtype=np.bool_)
    assert buf.storage.nbytes == b8.nbytes // 2


def _snapshot(st: RingStorage) -> tuple:
    return tuple(a.copy() for a in (st.obs_rec, st.rec, st.meta, st.cursor, st.size))


@pytest.mark.parametrize(
    "field,bad,shown",
    [
        ("obs", 0.5, "0.5"),
        ("obs", 2, "2"),
        ("obs", -1, "-1"),
        ("obs", np.nan, "nan"),
        ("obs", np.inf, "inf"),
        ("next_obs", 1.0 + 1e-9, "1.000000001"),  # not exactly 1 (float32 would round it to 1)
        ("next_obs", 3, "3"),
    ],
)
def test_bad_obs_refused_atomically(field, bad, shown):
    buf = samplers.make("per", 8, (2, 3), seed=0, obs_dtype=np.bool_)
    buf.add(*bits(3, 0, (2, 3)))
    before = _snapshot(buf.storage)
    obs, act, rew, nobs, term, steps = bits(4, 1, (2, 3))
    target = (obs if field == "obs" else nobs).astype(np.float64)
    target[2, 1, 0] = bad
    args = (target, act, rew, nobs, term, steps) if field == "obs" else (obs, act, rew, target, term, steps)
    with pytest.raises(ValueError, match=rf"^add: {field} must be 0 or 1 \(obs_dtype bool\), got {shown}.* \(row 2\)$"):
        buf.add(*args)
    for a, b in zip(before, _snapshot(buf.storage)):
        np.testing.assert_array_equal(a, b)
    assert len(buf) == 3
    # Exactly 0 or 1 in any numeric type is accepted, -0.0 included (it reads back as 0).
    target[2, 1, 0] = -0.0
    buf.add(*args)
    assert len(buf) == 7


def test_bad_obs_refused_grouped_and_other_dtypes():
    g = samplers.make_group("uniform", 2, 8, 4, seeds=[0, 1], obs_dtype=np.bool_)
    before = _snapshot(g.storage)
    obs = np.zeros((3, 4))
    obs[1, 3] = 7.0
    with pytest.raises(ValueError, match=r"obs must be 0 or 1 .*got 7\.0 \(row 1\)"):
        g.add([0, 1, 0], obs, [0, 1, 2], [0.0, 1.0, 2.0], np.zeros((3, 4)), [False] * 3, 1)
    with pytest.raises(ValueError, match="must be booleans or the numbers 0 and 1 .*dtype <U1"):
        g.add([0, 1, 0], np.full((3, 4), "1"), [0, 1, 2], [0.0, 1.0, 2.0], np.zeros((3, 4)), [False] * 3, 1)
    with pytest.raises(ValueError, match="dtype complex128"):
        g.add([0, 1, 0], np.zeros((3, 4), complex), [0, 1, 2], [0.0, 1.0, 2.0], np.zeros((3, 4)), [False] * 3, 1)
    # The existing checks keep their messages with bool observations.
    with pytest.raises(ValueError, match=r"reward is NaN or inf \(row 2\)"):
        g.add([0, 1, 0], np.zeros((3, 4)), [0, 1, 2], [0.0, 1.0, np.nan], np.zeros((3, 4)), [False] * 3, 1)
    with pytest.raises(ValueError, match=r"group index out of range \(row 0\)"):
        g.add([2, 1, 0], np.zeros((3, 4)), [0, 1, 2], [0.0, 1.0, 2.0], np.zeros((3, 4)), [False] * 3, 1)
    for a, b in zip(before, _snapshot(g.storage)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("good", [np.float32, "float32", "f4", np.dtype(np.float32), np.bool_, bool, "bool", "?"])
def test_obs_dtype_accepted(good):
    want = np.float32 if np.dtype(good) == np.float32 else np.bool_
    assert check_obs_dtype(good) == want
    assert samplers.make("uniform", 4, 2, obs_dtype=good).obs_dtype == want
    assert samplers.make_group("per", 2, 4, 2, seeds=[0, 1], obs_dtype=good).storage.obs_dtype == want


@pytest.mark.parametrize("bad", [np.float64, float, "uint8", np.int8, None, "nope", 3, object])
def test_obs_dtype_validated(bad):
    msg = r"^obs_dtype must be float32 or bool \(np\.float32 or np\.bool_\), got .*$"
    with pytest.raises(ValueError, match=msg):
        samplers.make("uniform", 4, 2, obs_dtype=bad)
    with pytest.raises(ValueError, match=msg):
        samplers.make_group("per_dpp", 2, 4, 2, seeds=[0, 1], obs_dtype=bad)
    with pytest.raises(ValueError, match=msg):
        RingStorage(1, 4, (2,), obs_dtype=bad)
    with pytest.raises(ValueError, match=msg):
        storage_bytes(1, 4, 2, bad)


def test_float32_layout_unchanged():
    """The default layout is the one float32 layout there was: one ``rec`` with the reward in column 2D."""
    st_ = RingStorage(1, 5, (3,))
    assert st_.obs_dtype == np.float32 and st_.rec.shape == (1, 5, 8) and st_.rec.dtype == np.float32
    st_.add(np.zeros(1, np.int64), np.array([[0.5, -2.0, 3.0]]), [1], [4.0], np.array([[1.0, 2.0, 3.0]]), [True], [2])
    np.testing.assert_array_equal(st_.rec[0, 0], np.float32([0.5, -2.0, 3.0, 1.0, 2.0, 3.0, 4.0, 0.0]))
    np.testing.assert_array_equal(st_.meta[0, 0], [1, 2, 1, 1])
