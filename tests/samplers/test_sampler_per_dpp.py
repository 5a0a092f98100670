"""dpp and per_dpp: diversity, distinctness, weights, refresh order, fills."""

from __future__ import annotations

import numpy as np
import pytest

from perdpp import samplers
from perdpp.samplers.features import transition_features


def clustered_buffer(name, n=600, seed=0, **params):
    """Most transitions in one tight cluster, a few spread out: PER batches repeat the cluster."""
    rng = np.random.default_rng(seed)
    buf = samplers.make(name, 1000, (4,), seed=seed, **params)
    centre = rng.normal(size=(n, 4)) * 0.05
    spread = rng.random(n) < 0.1
    obs = np.where(spread[:, None], rng.normal(size=(n, 4)) * 3, centre)
    buf.add(obs, np.zeros(n, int), np.zeros(n), obs, np.zeros(n, bool))
    return buf


def batch_log_det(batch, h):
    f = np.concatenate([batch.obs.reshape(len(batch), -1), batch.next_obs.reshape(len(batch), -1)], axis=1)
    diff = f[:, None] - f[None]
    L = np.exp(-(diff**2).sum(-1) / (2 * h * h)) + 1e-9 * np.eye(len(batch))
    return np.linalg.slogdet(L)[1]


def test_per_dpp_batches_are_more_diverse_than_per():
    per = clustered_buffer("per")
    pdpp = clustered_buffer("per_dpp", refresh="chosen")
    h = 1.0
    ld_per = np.mean([batch_log_det(per.sample(16), h) for _ in range(40)])
    ld_dpp = np.mean([batch_log_det(pdpp.sample(16), h) for _ in range(40)])
    assert ld_dpp > ld_per + 1.0


def test_dpp_more_diverse_than_uniform():
    uni = clustered_buffer("uniform")
    dpp = clustered_buffer("dpp")
    ld_uni = np.mean([batch_log_det(uni.sample(16), 1.0) for _ in range(30)])
    ld_dpp = np.mean([batch_log_det(dpp.sample(16), 1.0) for _ in range(30)])
    assert ld_dpp > ld_uni + 1.0


def test_per_dpp_distinct_indices_and_per_weights(td_fn):
    rng = np.random.default_rng(1)
    buf = samplers.make("per_dpp", 200, (3,), seed=5, alpha=0.6, beta0=0.4, weights="paper")
    buf.add(
        rng.normal(size=(150, 3)),
        rng.integers(0, 4, 150),
        rng.normal(size=150),
        rng.normal(size=(150, 3)),
        np.zeros(150, bool),
    )
    buf.update_priorities(np.arange(150), rng.exponential(size=150))
    tree = buf.sampler.tree
    before = tree.leaves(0)[:150].copy()
    p_min = before.min()
    b = buf.sample(24, td_fn=td_fn)
    assert len(set(b.indices.tolist())) == 24
    # Weights use the priorities the candidates were drawn with (Table 3.1 step 7).
    np.testing.assert_allclose(b.weights, (before[b.indices] / p_min) ** -0.4, rtol=1e-6)
    # ... and every chosen transition had its priority refreshed from td_fn (step 8).
    fresh = (np.abs(b.rewards).astype(np.float64) + 0.01 + 1e-6) ** 0.6
    np.testing.assert_allclose(tree.leaves(0)[b.indices], fresh, rtol=1e-6)


def test_refresh_candidates_calls_td_fn_on_all_k_before_selection():
    rng = np.random.default_rng(2)
    buf = samplers.make("per_dpp", 100, (2,), seed=0, candidate_multiple=3)
    buf.add(rng.normal(size=(80, 2)), np.zeros(80, int), np.zeros(80), rng.normal(size=(80, 2)), np.zeros(80, bool))
    seen = []

    def td_fn(cand):
        seen.append(cand)
        return np.full(len(cand), 7.0)

    b = buf.sample(10, td_fn=td_fn)
    assert len(seen) == 1 and len(seen[0]) == 30 and seen[0].obs.shape == (30, 2)
    leaves = buf.sampler.tree.leaves(0)
    np.testing.assert_allclose(leaves[np.unique(seen[0].indices)], (7.0 + 1e-6) ** 0.6)
    assert set(b.indices.tolist()) <= set(seen[0].indices.tolist())
    assert buf.stats()["refreshed"] == 30
    with pytest.raises(ValueError, match="td_fn"):
        buf.sample(10)
    with pytest.raises(ValueError, match="shape"):
        buf.sample(10, td_fn=lambda c: np.ones(3))
    with pytest.raises(ValueError, match="td_errors"):
        buf.sample(10, td_fn=lambda c: np.full(len(c), np.nan))


def test_refresh_chosen_never_calls_td_fn():
    buf = clustered_buffer("per_dpp", n=100, refresh="chosen")

    def boom(cand):
        raise AssertionError("td_fn must not be called with refresh='chosen'")

    b = buf.sample(8, td_fn=boom)
    assert len(set(b.indices.tolist())) == 8


def test_paper_shortfall_filled_by_priority_and_counted():
    buf = samplers.make("per_dpp", 50, (2,), seed=0, refresh="chosen", alpha=1.0, eps=0.0, weights="paper")
    rng = np.random.default_rng(0)
    buf.add(rng.normal(size=(20, 2)), np.zeros(20, int), np.zeros(20), rng.normal(size=(20, 2)), np.zeros(20, bool))
    td = np.zeros(20)
    td[3] = 1e6  # PER draws slot 3 almost always
    td[[0, 9, 12]] = [1e-3, 3e-3, 2e-3]  # next by priority
    buf.update_priorities(np.arange(20), td)
    b = buf.sample(4)
    assert b.indices[0] == 3 and b.indices.tolist()[1:] == [9, 12, 0]
    assert buf.stats()["shortfall_filled"] == 3 and buf.stats()["dpp_filled"] == 3


def test_all_duplicate_transitions_still_distinct():
    for name in ("dpp", "per_dpp"):
        buf = (
            samplers.make(name, 64, (2,), seed=1, refresh="chosen")
            if name == "per_dpp"
            else samplers.make(name, 64, (2,), seed=1)
        )
        buf.add(np.ones((64, 2)), np.zeros(64, int), np.zeros(64), np.ones((64, 2)), np.zeros(64, bool))
        b = buf.sample(16)
        assert len(set(b.indices.tolist())) == 16
        assert buf.stats()["dpp_filled"] == 15


def test_quality_kernel_prefers_high_priority():
    rng = np.random.default_rng(4)
    hi = lo = 0
    for kernel in ("diversity", "quality"):
        buf = samplers.make("per_dpp", 500, (2,), seed=3, refresh="chosen", kernel=kernel, alpha=1.0)
        buf.add(
            rng.normal(size=(400, 2)), np.zeros(400, int), np.zeros(400), rng.normal(size=(400, 2)), np.zeros(400, bool)
        )
        buf.update_priorities(np.arange(400), rng.exponential(size=400))
        leaves = buf.sampler.tree.leaves(0)
        mean_p = np.mean([leaves[buf.sample(16).indices].mean() for _ in range(30)])
        if kernel == "diversity":
            lo = mean_p
        else:
            hi = mean_p
    assert hi > lo


def test_too_few_transitions_for_distinct_batch():
    # dpp (uniform candidates, weights 1) has no shortfall rule: it refuses; per_dpp keeps every stored
    # transition and fills the rest by its weights rule, in both weight variants.
    buf = samplers.make("dpp", 10, (2,), seed=0)
    buf.add(np.zeros((3, 2)), np.zeros(3, int), np.zeros(3), np.zeros((3, 2)), np.zeros(3, bool))
    with pytest.raises(ValueError, match="distinct"):
        buf.sample(4)
    for weights in ("inclusion", "paper"):
        buf = samplers.make("per_dpp", 10, (2,), seed=0, weights=weights)
        obs = np.arange(6, dtype=np.float64).reshape(3, 2)
        buf.add(obs, np.zeros(3, int), np.zeros(3), obs + 1, np.zeros(3, bool))
        b = buf.sample(8, td_fn=lambda c: np.ones(len(c)))
        idx = np.asarray(b.indices).reshape(-1)
        assert idx.shape == (8,) and set(idx.tolist()) == {0, 1, 2}
        w = np.asarray(b.weights).reshape(-1)
        assert np.isfinite(w).all() and (w > 0).all()


def test_features_from_storage_match_array_features():
    from perdpp.samplers.features import storage_features_t

    buf = clustered_buffer("uniform", n=50)
    idx = np.arange(50, dtype=np.int64)
    b = buf.storage.gather(idx[None]).group(0)
    want = transition_features(b.obs, b.actions, b.rewards, b.next_obs)
    got = storage_features_t(buf.storage.rec, buf.storage.meta, buf.storage.obs_dim, 0, idx).T
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_features_from_a_gathered_batch_equal_the_storage_features_bit_for_bit():
    from perdpp.samplers.features import batch_features_t, storage_features_t

    buf = clustered_buffer("uniform", n=50)
    rng = np.random.default_rng(0)
    idx = rng.integers(0, 50, 40).astype(np.int64)  # repeats, as PER candidates
    b = buf.storage.gather(idx[None])
    for positions in (np.arange(40), np.unique(idx, return_index=True)[1], np.array([3])):
        positions = positions.astype(np.int64)
        got = batch_features_t(b.obs, b.next_obs, b.rewards, b.actions, 0, positions)
        want = storage_features_t(buf.storage.rec, buf.storage.meta, buf.storage.obs_dim, 0, idx[positions])
        np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))


def test_candidate_rows_point_at_the_chosen_transitions_in_the_candidate_batch():
    buf = clustered_buffer("per_dpp", candidate_multiple=4)
    seen = {}

    def td_fn(cand):
        seen["indices"] = cand.indices.copy()
        return np.ones(cand.indices.shape)

    b = buf.sample(16, td_fn=td_fn)
    rows = buf.sampler.candidate_rows  # [S = 1, B]
    assert rows.shape == (1, 16)
    rows = rows.reshape(-1)
    assert np.array_equal(seen["indices"].reshape(-1)[rows], b.indices.reshape(-1))


def test_no_candidate_rows_for_the_chosen_refresh_or_a_shortfall():
    buf = samplers.make("per_dpp", 50, (2,), seed=0, refresh="chosen")
    rng = np.random.default_rng(0)
    buf.add(rng.normal(size=(20, 2)), np.zeros(20, int), np.zeros(20), rng.normal(size=(20, 2)), np.zeros(20, bool))
    buf.sample(4)
    assert buf.sampler.candidate_rows is None
    short = samplers.make("per_dpp", 50, (2,), seed=0, alpha=1.0, eps=0.0, weights="paper")
    short.add(rng.normal(size=(20, 2)), np.zeros(20, int), np.zeros(20), rng.normal(size=(20, 2)), np.zeros(20, bool))
    td = np.full(20, 1e-3)
    td[3] = 1e6  # PER draws slot 3 almost always: fewer distinct candidates than the batch
    short.update_priorities(np.arange(20), td)
    short.sample(4, td_fn=lambda c: np.where(c.indices == 3, 1e6, 1e-3))
    assert short.stats()["shortfall_filled"] > 0 and short.sampler.candidate_rows is None


def test_inclusion_shortfall_rows_are_stage_one_draws():
    """With the inclusion weights a shortfall repeats stage-one draws: every row is a candidate."""
    buf = samplers.make("per_dpp", 50, (2,), seed=0, alpha=1.0, eps=0.0)
    rng = np.random.default_rng(0)
    buf.add(rng.normal(size=(20, 2)), np.zeros(20, int), np.zeros(20), rng.normal(size=(20, 2)), np.zeros(20, bool))
    td = np.full(20, 1e-9)
    td[3] = 1e6
    buf.update_priorities(np.arange(20), td)
    seen = []

    def fn(c):
        seen.append(c.indices.copy())
        return np.where(c.indices == 3, 1e6, 1e-9)

    b = buf.sample(4, td_fn=fn)
    rows = buf.sampler.candidate_rows
    assert buf.stats()["shortfall_filled"] > 0 and rows is not None
    np.testing.assert_array_equal(seen[0][rows], b.indices[None])


def _choose(buf, cand: np.ndarray, b: int, shuffle_u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage two of per_dpp (its kernel, the diversity kernel) on the slots ``cand`` [1, K] of ``buf``."""
    from perdpp.samplers.per_dpp import _choose_kernel

    k = cand.shape[1]
    g = buf.storage.gather(cand)
    chosen, prio, pos = (np.empty((1, b), dt) for dt in (np.int64, np.float64, np.int64))
    _choose_kernel(
        g.obs.reshape(1, k, -1),
        g.next_obs.reshape(1, k, -1),
        g.rewards,
        g.actions,
        cand,
        (cand + 1.0) / 100.0,  # a priority per slot, whatever its position
        np.ones((1, 128)),
        False,
        b,
        0.0,
        1e-10,
        shuffle_u,
        False,
        chosen,
        prio,
        pos,
        np.empty(1, np.int64),
        np.empty((1, k), np.int64),
        np.zeros(1, np.int64),
        np.zeros((1, 8)),
    )
    assert np.array_equal(cand[0, pos[0]], chosen[0])
    return chosen, prio, pos


def test_stage_two_chooses_the_same_slots_from_candidates_in_any_order():
    """Stratified draws arrive in slot order (the kernel then skips its stable sort); candidates in
    another order take the sort and, with the same shuffle, choose the same slots and priorities."""
    buf = clustered_buffer("uniform", n=80)
    rng = np.random.default_rng(3)
    idx = np.sort(rng.integers(0, 80, 64)).astype(np.int64)[None]  # repeats, ascending
    u = rng.random((1, 64))
    a, pa, _ = _choose(buf, idx, 16, u)
    b, pb, _ = _choose(buf, idx[:, rng.permutation(64)], 16, u)
    assert a.tolist() == b.tolist() and pa.tobytes() == pb.tobytes()


def test_first_pick_is_random_among_the_distinct_candidates():
    """Every first greedy gain ties with the diversity kernel: the shuffle makes the first pick uniform
    over the distinct candidates, not the lowest slot."""
    buf = clustered_buffer("uniform", n=80)
    rng = np.random.default_rng(4)
    idx = np.arange(0, 64, dtype=np.int64)[None]
    firsts = np.array([_choose(buf, idx, 8, rng.random((1, 64)))[0][0, 0] for _ in range(3200)])
    counts = np.bincount(firsts, minlength=64)
    assert counts[0] < 100  # 50 expected; slot order would give 3200
    chi2 = float(((counts - 50.0) ** 2 / 50.0).sum())
    assert chi2 < 120  # 63 degrees of freedom: p < 1e-4 above this


def test_stats_count_first_picks_and_the_centroid_correlation():
    buf = clustered_buffer("per_dpp", refresh="chosen")
    for _ in range(200):
        buf.sample(16)
    st = buf.stats()
    assert st["selection_calls"] == 200
    assert st["first_pick_lowest"] < 40  # about 200 / distinct candidates
    n, sx, sy, sxx, syy, sxy = st["keep_centroid_sums"]
    corr = (sxy / n - sx / n * sy / n) / np.sqrt((sxx / n - (sx / n) ** 2) * (syy / n - (sy / n) ** 2))
    assert corr > 0.2  # the DPP keeps the outliers of a clustered buffer
