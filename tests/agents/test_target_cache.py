"""The target-value cache of the candidates' TD pass: its bookkeeping, and a learner with it equal to one without."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from perdpp.agents.config import AgentConfig
from perdpp.agents.learner import Learner
from perdpp.agents.target_cache import TargetCache

from candidate_batches import ACTIONS, OBS, candidates, rows_of, storage


def test_misses_listed_once_and_held_until_the_version_or_the_generation_changes() -> None:
    cache = TargetCache(2, ACTIONS)
    idx = np.array([[3, 5, 3, 7], [0, 0, 0, 1]])
    gen = np.zeros_like(idx)
    nobs = np.arange(2 * 4 * OBS, dtype=np.float32).reshape(2, 4, OBS)
    miss_k, n_miss, rows = cache.misses(idx, gen, nobs)
    assert n_miss.tolist() == [3, 2]
    assert miss_k[0, :3].tolist() == [0, 1, 3] and miss_k[1, :2].tolist() == [0, 3]
    assert rows.shape == (2, 3, OBS)  # the most misses of a seed
    np.testing.assert_array_equal(rows[0, :3], nobs[0, [0, 1, 3]])
    np.testing.assert_array_equal(rows[1, 2:], nobs[1, :1])  # padding: a copy of the seed's first miss
    q_new = np.random.default_rng(0).random((2, 3, ACTIONS), dtype=np.float32)
    cache.store(q_new, idx, miss_k, n_miss)
    got = cache.read(idx)
    np.testing.assert_array_equal(got[0], q_new[0, [0, 1, 0, 2]])
    np.testing.assert_array_equal(got[1], q_new[1, [0, 0, 0, 1]])
    assert cache.misses(idx, gen, nobs)[2] is None  # all held
    gen2 = gen.copy()
    gen2[0, 1] = 1  # slot 5 of seed 0 was overwritten
    _, n_miss, _ = cache.misses(idx, gen2, nobs)
    assert n_miss.tolist() == [1, 0]
    cache.version += 1  # a target copy
    _, n_miss, _ = cache.misses(idx, gen2, nobs)
    assert n_miss.tolist() == [3, 2]


def test_growth_keeps_the_held_values() -> None:
    cache = TargetCache(1, ACTIONS)
    idx, gen = np.array([[2]]), np.zeros((1, 1), np.int64)
    miss_k, n_miss, _ = cache.misses(idx, gen, np.ones((1, 1, OBS), np.float32))
    cache.store(np.full((1, 1, ACTIONS), 7.0, np.float32), idx, miss_k, n_miss)
    far = np.array([[5000, 2]])
    _, n_miss, _ = cache.misses(far, np.zeros((1, 2), np.int64), np.ones((1, 2, OBS), np.float32))
    assert n_miss.tolist() == [1] and cache.values.shape[1] > 5000
    assert np.all(cache.read(np.array([[2]])) == 7.0)


@pytest.mark.parametrize("double", [False, True])
def test_a_learner_with_the_cache_equals_one_without(double: bool) -> None:
    """TD passes over duplicate-heavy candidates, updates (target copies every 3) and overwritten slots:
    TD errors, networks and losses equal bit for bit with and without the cache."""
    S, K, B, SLOTS = 3, 64, 16, 80
    cfg = AgentConfig(double=double, target_period=3)
    cached, plain = Learner(cfg, [0, 1, 2], OBS, ACTIONS), Learner(cfg, [0, 1, 2], OBS, ACTIONS, shortcuts=False)
    store = [storage(SLOTS, seed) for seed in range(S)]
    rng = np.random.default_rng(9)
    for step in range(14):
        idx = rng.integers(0, SLOTS if step > 4 else 12, (S, K))  # few distinct slots early on
        cand = candidates(store, idx)
        assert np.array_equal(cached.td_errors(cand), plain.td_errors(cand))
        rows = np.stack([rng.choice(K, size=B, replace=False) for _ in range(S)])
        chosen = rows_of(cand, rows)
        assert np.array_equal(cached.update(chosen, rows), plain.update(chosen, rows))
        for st in store:  # a few slots overwritten: new transitions, new generation
            hit = rng.integers(0, SLOTS, 3)
            st.next_obs[hit] = rng.random((3, OBS), dtype=np.float32)
            st.gen[hit] += 1
    assert torch.equal(cached.both, plain.both) and np.array_equal(cached.last_loss, plain.last_loss)


@pytest.mark.parametrize("double", [False, True])
def test_updates_without_a_candidate_pass_take_target_values_from_the_cache(double: bool) -> None:
    """Plain updates (uniform or PER replay: no TD pass before them) on batches that repeat slots, with
    overwritten slots and target copies every 4 updates: networks, losses and TD errors equal to full passes."""
    S, B, SLOTS = 2, 16, 30
    cfg = AgentConfig(double=double, target_period=4)
    cached, plain = Learner(cfg, [0, 1], OBS, ACTIONS), Learner(cfg, [0, 1], OBS, ACTIONS, shortcuts=False)
    store = [storage(SLOTS, seed) for seed in range(S)]
    rng = np.random.default_rng(3)
    for _ in range(12):
        batch = candidates(store, rng.integers(0, SLOTS, (S, B)))
        assert np.array_equal(cached.update(batch), plain.update(batch))
        for st in store:
            hit = rng.integers(0, SLOTS, 2)
            st.next_obs[hit] = rng.random((2, OBS), dtype=np.float32)
            st.gen[hit] += 1
    assert cached._target_cache.values.shape[1] > 0  # the cache was used
    assert torch.equal(cached.both, plain.both) and np.array_equal(cached.last_loss, plain.last_loss)
