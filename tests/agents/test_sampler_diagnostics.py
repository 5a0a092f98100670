"""Sampler diagnostics: kernels against naive numpy, reuse separates PER from uniform, curves carry the keys."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp import agents, samplers
from perdpp.agents import sampler_diagnostics as sd
from perdpp.agents.update import Updater
from perdpp.envs.dynamics import observation_table
from perdpp.samplers.storage import GENERATION

D, A = 4, 3


def _naive_features(obs, next_obs, rewards, actions, mean, scale):
    x = np.concatenate([obs, next_obs, rewards[:, None], np.eye(A)[actions]], axis=1).astype(np.float64)
    return (x - mean) * scale


def _naive_diversity(x, h, jitter):
    diff = x[:, None, :] - x[None, :, :]
    sq = (diff**2).sum(-1)
    iu = np.triu_indices(x.shape[0], 1)
    spread = np.sqrt(sq[iu]).mean()
    sign, logdet = np.linalg.slogdet(np.exp(-sq / (2 * h * h)) + jitter * np.eye(x.shape[0]))
    assert sign > 0
    return spread, logdet


@st.composite
def _batches(draw):
    s = draw(st.integers(1, 3))
    b = draw(st.integers(2, 24))
    seed = draw(st.integers(0, 2**32 - 1))
    dup = draw(st.booleans())
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(s, b, D)).astype(np.float32)
    nobs = rng.normal(size=(s, b, D)).astype(np.float32)
    rew = rng.choice([-5.0, -1.0, 1.0, 5.0], size=(s, b)).astype(np.float32)
    act = rng.integers(0, A, size=(s, b))
    if dup:  # repeated transitions, as draws with replacement give
        src = rng.integers(0, b, size=b)
        obs, nobs, rew, act = obs[:, src], nobs[:, src], rew[:, src], act[:, src]
    f = 2 * D + 1 + A
    mean = rng.normal(size=(s, f))
    scale = rng.uniform(0.0, 2.0, size=(s, f))
    scale[:, 0] = 0.0  # a feature constant at the reference
    h = rng.uniform(0.5, 5.0, size=s)
    return obs, nobs, rew, act, mean, scale, h


@settings(deadline=None, max_examples=60)
@given(_batches())
def test_batch_diversity_matches_numpy(case) -> None:
    obs, nobs, rew, act, mean, scale, h = case
    s = obs.shape[0]
    spread, logdet = np.empty(s), np.empty(s)
    sd.batch_diversity(obs, nobs, rew, act, mean, scale, h, sd.LOGDET_JITTER, spread, logdet)
    for g in range(s):
        x = _naive_features(obs[g], nobs[g], rew[g], act[g], mean[g], scale[g])
        want_spread, want_logdet = _naive_diversity(x, h[g], sd.LOGDET_JITTER)
        assert spread[g] == pytest.approx(want_spread, rel=1e-9, abs=1e-12)
        # The log-det of a near-singular kernel is ill-conditioned: compare to what that allows.
        assert logdet[g] == pytest.approx(want_logdet, rel=1e-7, abs=1e-6)


@settings(deadline=None, max_examples=40)
@given(st.integers(2, 120), st.integers(0, 2**32 - 1))
def test_reference_scale_matches_numpy(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    g = samplers.make_group("uniform", 1, 200, (D,), seeds=[0], num_actions=A)
    obs = rng.integers(0, 3, size=(n, D)).astype(np.float32)
    act = rng.integers(0, A - 1, size=n)  # the last action never taken: a constant one-hot column
    rew = rng.normal(size=n)
    nobs = rng.integers(0, 3, size=(n, D)).astype(np.float32)
    g.add(np.zeros(n, dtype=np.int64), obs, act, rew, nobs, np.zeros(n, dtype=bool))
    mean, scale, h = sd.reference_scale(g.storage.rec[0], g.storage.meta[0], D, n, A)
    x = np.concatenate([obs, nobs, rew.astype(np.float32)[:, None], np.eye(A)[act]], axis=1).astype(np.float64)
    std = x.std(axis=0)
    np.testing.assert_allclose(mean, x.mean(axis=0), rtol=1e-12, atol=1e-12)
    const = std <= 1e-12 * np.maximum(1.0, np.abs(x.mean(axis=0)))
    assert const[2 * D + A]  # the untaken action
    np.testing.assert_allclose(scale[~const], 1.0 / std[~const], rtol=1e-12)
    assert np.all(scale[const] == 0.0)
    z = (x - mean) * scale
    dist = np.sqrt(((z[:, None] - z[None]) ** 2).sum(-1))[np.triu_indices(n, 1)]
    positive = dist[dist > 0]
    assert h == pytest.approx(float(np.median(positive)) if positive.size else 1.0, rel=1e-9)


@settings(deadline=None, max_examples=40)
@given(st.integers(0, 2**32 - 1), st.integers(1, 30))
def test_draw_counts_and_corrected_sums_match_dict(seed: int, updates: int) -> None:
    """Counts and sums of w ** 2 per (slot, generation): a rewritten slot's restart."""
    rng = np.random.default_rng(seed)
    s, c, b = 2, 12, 5
    draws = np.zeros((s, c, 2), dtype=np.int64)
    draws[..., 1] = -1
    gen_now = np.ones((s, c), dtype=np.int64)
    corrected = np.zeros((s, c))
    naive: dict[tuple[int, int, int], int] = {}
    naive_sum: dict[tuple[int, int, int], float] = {}
    for _ in range(updates):
        idx = rng.integers(0, c, size=(s, b))
        gen_now[rng.random((s, c)) < 0.1] += 1  # some slots rewritten between updates
        gens = gen_now[np.arange(s)[:, None], idx]
        w = rng.uniform(0.1, 2.0, (s, b)).astype(np.float32)
        sd.add_corrected(idx, gens, w, 2.0, draws, corrected)
        for g in range(s):
            for k in range(b):
                key = (g, int(idx[g, k]), int(gens[g, k]))
                naive[key] = naive.get(key, 0) + 1
                naive_sum[key] = naive_sum.get(key, 0.0) + float(w[g, k]) ** 2
    for g in range(s):
        for slot in range(c):
            key = (g, slot, int(gen_now[g, slot]))
            current = draws[g, slot, 1] == gen_now[g, slot]
            assert (draws[g, slot, 0] if current else 0) == naive.get(key, 0)
            if naive.get(key, 0):
                assert corrected[g, slot] == pytest.approx(naive_sum[key], rel=1e-12)


@settings(deadline=None, max_examples=60)
@given(st.lists(st.integers(0, 50), min_size=1, max_size=300))
def test_gini_and_top_share_match_definitions(values: list[int]) -> None:
    x = np.array(values, dtype=np.int64)
    n, total = x.size, x.sum()
    if total == 0:
        assert sd.gini(x) is None and sd.top_share(x) is None
        return
    # Gini as the mean absolute difference over twice the mean.
    want = np.abs(x[:, None] - x[None, :]).sum() / (2.0 * n * n * x.mean())
    assert sd.gini(x) == pytest.approx(want, abs=1e-12)
    top = max(1, math.ceil(0.01 * n))
    assert sd.top_share(x) == pytest.approx(np.sort(x)[::-1][:top].sum() / total, abs=1e-12)


def test_cell_keys_count_distinct_cells_and_agents() -> None:
    grid = np.zeros((7, 5), dtype=bool)
    table = observation_table(grid, (6, 4))
    rng = np.random.default_rng(3)
    cells = rng.integers(0, 35, size=(2, 40))
    keys = np.empty((2, 40), dtype=np.int64)
    sd.cell_keys(table[cells], 10, keys)
    for g in range(2):
        assert np.unique(keys[g]).size == np.unique(cells[g]).size
    # A multi-agent observation: the identity one-hot after ID_START makes (agent, cell) the key.
    k = 3
    agent = rng.integers(0, k, size=(1, 40))
    obs = np.zeros((1, 40, sd.ID_START + k), dtype=np.float32)
    obs[..., :10] = table[cells[:1]]
    obs[0, np.arange(40), sd.ID_START + agent[0]] = 1.0
    mk = np.empty((1, 40), dtype=np.int64)
    sd.cell_keys(obs, sd.ID_START, mk)
    assert np.unique(mk).size == len(set(zip(agent[0].tolist(), cells[0].tolist())))


def _skewed_group(name: str, n: int = 2000, capacity: int = 4000) -> samplers.GroupedReplay:
    """A buffer of ``n`` distinct transitions whose |TD| (the priorities PER draws by) are heavy-tailed."""
    rng = np.random.default_rng(11)
    g = samplers.make_group(name, 1, capacity, (D,), seeds=[5], num_actions=A)
    obs = rng.normal(size=(n, D)).astype(np.float32)
    g.add(np.zeros(n, dtype=np.int64), obs, rng.integers(0, A, n), rng.normal(size=n), obs + 1, np.zeros(n, bool))
    td = rng.pareto(1.0, size=(1, n))  # a few large errors, many small ones
    g.update_priorities(np.arange(n)[None, :], td)
    return g


def _epoch_of(name: str, updates: int = 300, batch: int = 32) -> dict[str, float | None]:
    g = _skewed_group(name)
    diag = sd.SamplerDiagnostics(g.storage, g.num_actions)
    for _ in range(updates):
        diag.observe(g.sample(batch))  # priorities left as set: the skew persists
    return diag.close_epoch()[0]


def test_per_reuse_is_more_concentrated_than_uniform() -> None:
    uni, per = _epoch_of("uniform"), _epoch_of("per")
    assert uni["reuse_gini"] is not None and per["reuse_gini"] is not None
    assert uni["reuse_gini"] < per["reuse_gini"]
    assert uni["reuse_top1"] < per["reuse_top1"]
    assert 0.0 <= uni["reuse_gini"] < 0.6  # ~9600 draws over 2000 transitions: Poisson spread only
    assert uni["start_cells"] <= 2000 and per["start_cells"] < uni["start_cells"]


def test_close_epoch_resets_and_counts_only_held_transitions() -> None:
    g = samplers.make_group("uniform", 2, 50, (D,), seeds=[0, 1], num_actions=A)
    rng = np.random.default_rng(0)
    n = 40
    for s in range(2):
        g.add(
            np.full(n, s),
            rng.normal(size=(n, D)).astype(np.float32),
            rng.integers(0, A, n),
            rng.normal(size=n),
            rng.normal(size=(n, D)).astype(np.float32),
            np.zeros(n, bool),
        )
    diag = sd.SamplerDiagnostics(g.storage, A, diversity_every=1)
    assert diag.close_epoch() == [dict.fromkeys(sd.KEYS)] * 2
    for _ in range(10):
        diag.observe(g.sample(8))
    first = diag.close_epoch()
    per_dpp_only = {"first_pick_lowest", "keep_centroid_corr"}
    assert all(set(r) == set(sd.KEYS) for r in first)
    assert all(isinstance(v, float) for r in first for k, v in r.items() if k not in per_dpp_only)
    assert all(r[k] is None for r in first for k in per_dpp_only)
    assert diag.close_epoch() == [dict.fromkeys(sd.KEYS)] * 2  # nothing since: reset
    # Rewrite every slot of group 0: the draws of the old transitions no longer count.
    b = g.sample(8)
    diag.observe(b)
    g.add(
        np.zeros(50, dtype=np.int64),
        rng.normal(size=(50, D)).astype(np.float32),
        rng.integers(0, A, 50),
        rng.normal(size=50),
        rng.normal(size=(50, D)).astype(np.float32),
        np.zeros(50, bool),
    )
    assert np.all(g.storage.meta[0, :n, GENERATION] == 2)  # the 40 drawn-from slots, each rewritten once
    out = diag.close_epoch()
    assert out[0]["reuse_gini"] is None and out[0]["reuse_top1"] is None  # no held transition was drawn
    assert out[1]["reuse_gini"] is not None


# A run whose first epoch ends before the first update: the keys are None there, floats after.
TINY = {
    "env.max_episode_steps": 30,
    "train.epochs": 3,
    "train.epoch_steps": 100,
    "agent.learning_starts": 150,
    "agent.eps_decay_steps": 300,
    "agent.target_period": 50,
}


@pytest.mark.parametrize("agent, sampler", [("dqn", "per"), ("pded", None)])
def test_curves_carry_the_keys_and_training_is_unchanged(
    agent: str, sampler: str | None, small_map: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = agents.build(agent, sampler, {**TINY, "env.map": small_map})
    on = agents.train(cfg, [0, 1])
    for r in on:
        assert [c["batch_logdet"] is None for c in r.curve] == [True, False, False]
        per_dpp_only = {"first_pick_lowest", "keep_centroid_corr"}
        for c in r.curve[1:]:
            assert all(isinstance(c[k], float) for k in sd.KEYS if k not in per_dpp_only)
            assert all((c[k] is None) == (agent != "pded") for k in per_dpp_only)
            assert c["inclusion_cv"] >= 0.0 and 0.0 <= c["never_drawn"] <= 1.0
            assert c["batch_logdet"] <= 0.0 and c["batch_spread"] > 0.0 and 0.0 <= c["reuse_gini"] <= 1.0
            assert 0.0 < c["reuse_top1"] <= 1.0 and c["start_cells"] >= 1.0
    monkeypatch.setattr(sd.SamplerDiagnostics, "observe", lambda self, batch, weight_exponent=1.0: None)
    off = agents.train(cfg, [0, 1])
    timing = {"wall_s", "steps_per_s", "timing", "clustering_s"}
    for a, b in zip(on, off):
        da, db = a.to_dict(), b.to_dict()
        for d in (da, db):
            for k in timing:
                d.pop(k, None)
            d["curve"] = [{k: v for k, v in c.items() if k not in timing and k not in sd.KEYS} for c in d["curve"]]
        assert da == db


def test_updater_close_epoch_before_any_update_is_none(small_map: str) -> None:
    from perdpp.agents.learner import Learner
    from perdpp.agents.loop import make_buffer

    cfg = agents.build("dqn", overrides={**TINY, "env.map": small_map})
    buf = make_buffer(cfg, [0, 1], 10)
    up = Updater(Learner(cfg.agent, [0, 1], 10, 8), buf, cfg.agent.batch_size)
    assert up.close_epoch() == [dict.fromkeys(sd.KEYS)] * 2


def test_inclusion_cv_and_never_drawn_equal_a_numpy_reference() -> None:
    """Over the transitions held all epoch: sums of w ** (1 / beta) per transition, their CV, and the
    share never drawn; transitions written during the epoch are left out."""
    g = samplers.make_group("uniform", 1, 64, (D,), seeds=[0], num_actions=A)
    rng = np.random.default_rng(5)

    def add(n: int) -> None:
        g.add(
            np.zeros(n, np.int64),
            rng.normal(size=(n, D)).astype(np.float32),
            rng.integers(0, A, n),
            rng.normal(size=n),
            rng.normal(size=(n, D)).astype(np.float32),
            np.zeros(n, bool),
        )

    add(30)
    diag = sd.SamplerDiagnostics(g.storage, A)
    diag.observe(g.sample(4))
    diag.close_epoch()  # the next epoch starts with 30 transitions held
    add(10)  # slots 30-39: written during the epoch
    totals = np.zeros(30)
    drawn = np.zeros(30, int)
    for _ in range(20):
        b = g.sample(6)
        b.weights[...] = rng.uniform(0.1, 1.0, b.weights.shape).astype(np.float32)
        diag.observe(b, weight_exponent=0.5)
        for slot, w in zip(b.indices[0], b.weights[0]):
            if slot < 30:
                totals[slot] += float(w) ** 2
                drawn[slot] += 1
    row = diag.close_epoch()[0]
    assert row["inclusion_cv"] == pytest.approx(totals.std() / totals.mean(), rel=1e-12)
    assert row["never_drawn"] == pytest.approx((drawn == 0).mean())
