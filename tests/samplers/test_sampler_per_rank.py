"""Rank-based PER against naive numpy references: the maintained order, the draw, the weights, updates, params."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chisquare

from perdpp import samplers
from perdpp.samplers.ieee_math import power_of

OBS = (2,)


def _rows(n: int, rng: np.random.Generator) -> tuple:
    return (
        rng.normal(size=(n,) + OBS),
        rng.integers(0, 3, n),
        rng.normal(size=n),
        rng.normal(size=(n,) + OBS),
        np.zeros(n, bool),
    )


def _filled(capacity: int, n: int, seed: int = 0, **params: object) -> samplers.ReplayBuffer:
    buf = samplers.make("per_rank", capacity, OBS, seed=seed, **params)
    buf.add(*_rows(n, np.random.default_rng(seed)))
    return buf


def _naive_order(keys: np.ndarray) -> np.ndarray:
    """Slots by key descending, ties by ascending slot."""
    return np.lexsort((np.arange(keys.size), -keys))


def _naive_mass(n: int, alpha: float) -> np.ndarray:
    """``H[r] = sum_{j <= r} j^-alpha``, ``H[0] = 0``, by numpy."""
    return np.concatenate([[0.0], np.cumsum(np.arange(1, n + 1, dtype=np.float64) ** -alpha)])


class _Model:
    """The stored keys of a group of buffers, kept by the rule's definition alone."""

    def __init__(self, groups: int, capacity: int) -> None:
        self.keys = np.zeros((groups, capacity))
        self.size = np.zeros(groups, np.int64)
        self.cursor = np.zeros(groups, np.int64)
        self.max_key = np.ones(groups)
        self.capacity = capacity

    def add(self, owner: np.ndarray) -> None:
        for s in owner:
            self.keys[s, self.cursor[s]] = self.max_key[s]
            self.cursor[s] = (self.cursor[s] + 1) % self.capacity
            self.size[s] = min(self.size[s] + 1, self.capacity)

    def update(self, indices: np.ndarray, td: np.ndarray, stale: np.ndarray) -> int:
        for s in range(indices.shape[0]):
            for i, v, dead in zip(indices[s], td[s], stale[s]):
                if not dead:
                    self.keys[s, i] = v
                    self.max_key[s] = max(self.max_key[s], v)
        return int((~stale).sum())


@settings(deadline=None, max_examples=40)
@given(
    groups=st.integers(1, 3),
    capacity=st.integers(1, 24),
    seed=st.integers(0, 2**31 - 1),
    steps=st.integers(1, 12),
)
def test_the_order_is_the_naive_sort_after_adds_wraps_and_updates(groups: int, capacity: int, seed: int, steps: int):
    rng = np.random.default_rng(seed)
    buf = samplers.make_group("per_rank", groups, capacity, OBS, seeds=list(range(groups)))
    sampler = buf.sampler
    model = _Model(groups, capacity)
    for _ in range(steps):
        n = int(rng.integers(1, 2 * capacity + 2))  # sometimes more rows than a ring holds, in one call
        owner = rng.integers(0, groups, n)
        buf.add(owner, *_rows(n, rng))
        model.add(owner)
        if (buf.sizes() == 0).any():
            continue
        b = buf.sample(int(rng.integers(1, 8)))
        written = set()
        if rng.random() < 0.5:  # overwrite some sampled slots before the update reaches them
            m = int(rng.integers(1, capacity + 1))
            late = rng.integers(0, groups, m)
            slots = buf.add(late, *_rows(m, rng))
            model.add(late)
            written = set(zip(late.tolist(), slots.tolist()))
        stale = np.array([[(s, int(i)) in written for i in row] for s, row in enumerate(b.indices)]).reshape(
            b.indices.shape
        )
        # Few distinct values, so ties are common; some above the running maximum.
        td = rng.integers(0, 5, b.indices.shape) * 0.5
        if rng.random() < 0.5:
            assert buf.update_priorities(b, td) == model.update(b.indices, td, stale)
        else:  # bare indices: no generation check
            assert buf.update_priorities(b.indices, td) == model.update(b.indices, td, np.zeros_like(stale))
    np.testing.assert_array_equal(sampler.count, model.size)
    np.testing.assert_array_equal(sampler.max_key, model.max_key)
    for s in range(groups):
        n = model.size[s]
        np.testing.assert_array_equal(sampler.keys[s, :n], model.keys[s, :n])
        np.testing.assert_array_equal(sampler.sorted_slots(s), _naive_order(model.keys[s, :n]))


def test_new_transitions_get_the_running_maximum_and_rank_at_the_top():
    buf = _filled(6, 4)
    sp = buf.group.sampler
    np.testing.assert_array_equal(sp.keys[0, :4], 1.0)  # initially 1, as per's maximum priority
    np.testing.assert_array_equal(sp.sorted_slots(), [0, 1, 2, 3])
    assert buf.update_priorities(np.arange(4), np.array([0.5, 3.0, 0.0, 2.0])) == 4
    np.testing.assert_array_equal(sp.sorted_slots(), [1, 3, 0, 2])
    buf.add(*_rows(3, np.random.default_rng(1)))  # slots 4, 5, then 0 (the ring wraps)
    np.testing.assert_array_equal(sp.keys[0], [3.0, 3.0, 0.0, 2.0, 3.0, 3.0])
    np.testing.assert_array_equal(sp.sorted_slots(), [0, 1, 4, 5, 3, 2])
    assert buf.stats()["max_key"] == 3.0


def test_capacity_one_and_more_rows_than_capacity_in_one_add():
    buf = samplers.make("per_rank", 1, OBS, seed=0)
    with pytest.raises(ValueError, match="empty"):
        buf.sample(1)
    buf.add(*_rows(3, np.random.default_rng(0)))
    b = buf.sample(4)
    np.testing.assert_array_equal(b.indices, 0)
    np.testing.assert_array_equal(b.weights, 1.0)
    assert buf.update_priorities(b, np.full(4, 2.0)) == 4
    np.testing.assert_array_equal(buf.group.sampler.sorted_slots(), [0])


def _set_keys(buf: samplers.ReplayBuffer, td: np.ndarray) -> None:
    assert buf.update_priorities(np.arange(td.size), td) == td.size


@pytest.mark.parametrize("alpha,batch", [(0.7, 1), (0.7, 7), (0.0, 5), (2.0, 3)])
def test_ranks_are_drawn_with_probability_rank_to_the_minus_alpha(alpha: float, batch: int):
    n = 12
    buf = _filled(16, n, seed=3, alpha=alpha)  # not full: ranks run over the N held, not the capacity
    td = np.random.default_rng(4).permutation(n) * 0.25
    _set_keys(buf, td)
    order = _naive_order(td)
    rank_of = np.empty(n, np.int64)
    rank_of[order] = np.arange(1, n + 1)
    counts = np.zeros(n)
    draws = 0
    while draws < 60_000:
        np.add.at(counts, rank_of[buf.sample(batch).indices] - 1, 1)
        draws += batch
    p = np.arange(1, n + 1, dtype=np.float64) ** -alpha
    assert chisquare(counts, p / p.sum() * draws).pvalue > 1e-3


@settings(deadline=None, max_examples=40)
@given(
    n=st.integers(1, 60),
    b=st.integers(1, 40),
    alpha=st.sampled_from([0.0, 0.5, 0.6, 0.7, 1.0, 3.0]),
    seed=st.integers(0, 2**31 - 1),
)
def test_the_draw_is_the_inverse_cdf_of_the_stratified_targets(n: int, b: int, alpha: float, seed: int):
    rng = np.random.default_rng(seed)
    buf = _filled(64, n, seed=seed % 1000, alpha=alpha)
    td = rng.integers(0, 6, n) * 0.5
    _set_keys(buf, td)
    sp = buf.group.sampler
    u = rng.random((1, b))
    idx, rank, _ = sp.draw(u, 0.4)
    h = sp.rank_mass
    np.testing.assert_allclose(h[: n + 1], _naive_mass(n, alpha), rtol=1e-13)
    targets = (np.arange(b) + u[0]) / b * h[n]
    want = np.minimum(np.searchsorted(h[1 : n + 1], targets, side="right") + 1, n)  # the first r with H[r] > t
    np.testing.assert_array_equal(rank[0], want)
    np.testing.assert_array_equal(idx[0], _naive_order(td)[want - 1])


def test_a_target_on_a_boundary_takes_the_rank_above_it():
    buf = _filled(8, 4, alpha=0.0)  # H[r] = r exactly
    idx, rank, _ = buf.group.sampler.draw(np.zeros((1, 4)), 0.4)  # targets 0, 1, 2, 3 = H[0 .. 3]
    np.testing.assert_array_equal(rank[0], [1, 2, 3, 4])  # H[r-1] <= t < H[r]
    np.testing.assert_array_equal(idx[0], [0, 1, 2, 3])


def test_sample_uses_the_groups_generator_and_gathers_the_drawn_slots():
    buf = _filled(40, 30, seed=7)
    _set_keys(buf, np.random.default_rng(1).exponential(size=30))
    twin = np.random.default_rng(7)  # the buffer's own generator, replayed
    sp = buf.group.sampler
    for _ in range(3):
        b = buf.sample(9)
        idx, _, w = sp.draw(twin.random((1, 9)), buf.stats()["beta"])
        np.testing.assert_array_equal(b.indices, idx[0])
        np.testing.assert_array_equal(b.weights, w[0])
        ref = buf.storage.gather(idx)
        np.testing.assert_array_equal(b.obs, ref.obs[0])
        np.testing.assert_array_equal(b.rewards, ref.rewards[0])


@pytest.mark.parametrize("norm", ["buffer", "batch"])
def test_weights_are_rank_over_n_to_the_alpha_beta(norm: str):
    alpha, beta0, n = 0.7, 0.5, 37
    buf = _filled(50, n, seed=1, alpha=alpha, beta0=beta0, beta_steps=3, weight_norm=norm)
    td = np.random.default_rng(2).exponential(size=n)
    _set_keys(buf, td)
    rank_of = np.empty(n, np.int64)
    rank_of[_naive_order(td)] = np.arange(1, n + 1)
    for _call in range(5):
        b = buf.sample(16)
        beta = buf.stats()["beta"]
        r = rank_of[b.indices].astype(np.float64)
        scale = n if norm == "buffer" else r.max()
        assert np.array_equal(b.weights.view(np.uint32), power_of(r / scale, alpha * beta, np.float32).view(np.uint32))
        np.testing.assert_allclose(b.weights, ((r / scale) ** (alpha * beta)).astype(np.float32), rtol=2**-23)
        # Schaul et al.'s definition, (N P(i))^-beta over its largest over the buffer (or batch).
        p = np.arange(1, n + 1, dtype=np.float64) ** -alpha
        prob = p / p.sum()
        w = (n * prob[rank_of[b.indices] - 1]) ** -beta
        max_w = (n * prob[-1]) ** -beta if norm == "buffer" else w.max()
        np.testing.assert_allclose(b.weights, w / max_w, rtol=1e-6)
        assert b.weights.dtype == np.float32 and np.all((b.weights > 0) & (b.weights <= 1.0))
    assert beta == 1.0  # annealed as per's


def test_a_group_draws_as_its_buffers_would_alone():
    seeds = [5, 6, 7]
    group = samplers.make_group("per_rank", 3, 20, OBS, seeds=seeds)
    singles = [samplers.make("per_rank", 20, OBS, seed=s) for s in seeds]
    rng = np.random.default_rng(0)
    for _ in range(12):
        n = int(rng.integers(1, 9))
        owner = rng.integers(0, 3, n)
        rows = _rows(n, rng)
        group.add(owner, *rows)
        for s, single in enumerate(singles):
            m = owner == s
            if m.any():
                single.add(*(x[m] for x in rows))
        if (group.sizes() == 0).any():
            continue
        gb = group.sample(5)
        td = rng.integers(0, 4, (3, 5)) * 1.5
        for s, single in enumerate(singles):
            sb = single.sample(5)
            for f in dataclasses.fields(samplers.Batch):
                np.testing.assert_array_equal(getattr(gb, f.name)[s], getattr(sb, f.name), err_msg=f.name)
            single.update_priorities(sb, td[s])
        group.update_priorities(gb, td)
        for s, single in enumerate(singles):
            np.testing.assert_array_equal(group.sampler.sorted_slots(s), single.group.sampler.sorted_slots())
    assert group.stats()["samples"] > 0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, -0.5])
def test_bad_td_is_rejected_before_anything_changes(bad: float):
    group = samplers.make_group("per_rank", 2, 8, OBS, seeds=[0, 1])
    rng = np.random.default_rng(0)
    group.add(np.repeat([0, 1], 8), *_rows(16, rng))
    sp = group.sampler
    b = group.sample(4)
    group.update_priorities(b, rng.random((2, 4)))
    before = [x.copy() for x in (sp.keys, sp.order, sp.count, sp.max_key)]
    td = np.full((2, 4), 9.0)  # group 0's row is valid and would be written first
    td[1, 2] = bad
    with pytest.raises(ValueError, match="td_errors"):
        group.update_priorities(b, td)
    for got, want in zip((sp.keys, sp.order, sp.count, sp.max_key), before):
        np.testing.assert_array_equal(got, want)


def test_index_out_of_the_filled_range_is_rejected():
    buf = _filled(10, 3)
    with pytest.raises(ValueError, match="index"):
        buf.update_priorities(np.array([5]), np.ones(1))
    np.testing.assert_array_equal(buf.group.sampler.keys[0, :3], 1.0)


def test_updates_to_slots_overwritten_since_sampling_are_skipped():
    buf = _filled(4, 4)
    sp = buf.group.sampler
    b = buf.sample(4)
    buf.add(*_rows(1, np.random.default_rng(5)))  # the ring is full: slot 0 takes a new transition
    applied = buf.update_priorities(b, np.full(4, 0.25))
    assert applied == int(np.sum(b.indices != 0))
    assert sp.keys[0, 0] == 1.0  # the new transition keeps the maximum key, not the stale 0.25
    np.testing.assert_array_equal(sp.keys[0, np.unique(b.indices[b.indices != 0])], 0.25)
    assert sp.sorted_slots()[0] == 0


@pytest.mark.parametrize(
    "param,value",
    [
        ("alpha", -0.1),
        ("alpha", np.nan),
        ("beta0", 1.5),
        ("beta0", -0.1),
        ("beta_steps", 0),
        ("beta_steps", 2.5),
        ("weight_norm", "max"),
    ],
)
def test_bad_params_are_one_line_errors_naming_the_parameter(param: str, value: object):
    with pytest.raises(ValueError, match=f"^{param} must") as err:
        samplers.make("per_rank", 10, OBS, **{param: value})
    assert "\n" not in str(err.value)


def test_the_params_are_pers_and_eps_is_not_one():
    per = {f.name: f for f in dataclasses.fields(samplers.get("per").Params)}
    for f in dataclasses.fields(samplers.get("per_rank").Params):
        assert (f.default, f.metadata) == (per[f.name].default, per[f.name].metadata), f.name
    assert samplers.param_defaults("per_rank") == {
        "alpha": 0.6,
        "beta0": 0.4,
        "beta_steps": 50_000,
        "weight_norm": "buffer",
    }
    with pytest.raises(ValueError, match="unknown parameter.*'eps'.*valid: alpha"):
        samplers.make("per_rank", 10, OBS, eps=1e-6)
