"""The slot-index samplers against the storage-backed rules they restate.

Fed the same transitions and the same generator seed, ``PERIndexSampler``,
``PERDPPIndexSampler``, ``DPPIndexSampler``, ``LaBERIndexSampler`` and
``PERLaBERIndexSampler`` choose the same slots with the same weights as
``samplers.make("per" | "per_dpp" | "dpp" | "laber" | "per_laber")``.
"""

from __future__ import annotations

import numpy as np
import pytest

from perdpp import samplers
from perdpp.samplers import DPPIndexSampler, PERDPPIndexSampler, PERIndexSampler
from perdpp.samplers.index_sampler import LaBERIndexSampler, PERLaBERIndexSampler
from perdpp.samplers.registry import build_params

CAP, D = 300, 3


def _data(n: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, D)).astype(np.float32)
    nobs = rng.normal(size=(n, D)).astype(np.float32)
    return obs, rng.integers(0, 4, n), rng.normal(size=n).astype(np.float32), nobs, rng.random(n) < 0.1


def _fill(buf, idx, n: int):
    obs, act, rew, nobs, term = _data(n)
    slots = buf.add(obs, act, rew, nobs, term)
    idx.add(slots)
    return obs, act, rew, nobs


@pytest.mark.parametrize("weight_norm", ["buffer", "batch"])
def test_per_index_matches_per(weight_norm: str) -> None:
    buf = samplers.make("per", CAP, D, seed=7, weight_norm=weight_norm)
    idx = PERIndexSampler(CAP, build_params("per", {"weight_norm": weight_norm}), np.random.default_rng(7))
    _fill(buf, idx, 450)  # wraps the ring
    td_rng = np.random.default_rng(3)
    for _ in range(20):
        batch = buf.sample(32)
        slots, weights = idx.sample(32)
        np.testing.assert_array_equal(slots, batch.indices)
        np.testing.assert_array_equal(weights, batch.weights)
        td = td_rng.random(32) * 5
        assert idx.update(slots, td) == buf.update_priorities(batch.indices, td)
    np.testing.assert_array_equal(idx.tree.sums, buf.sampler.tree.sums)
    assert idx.beta == buf.stats()["beta"]


@pytest.mark.parametrize(
    "params",
    [{}, {"kernel": "quality", "weight_norm": "batch"}, {"refresh": "chosen"}, {"weights": "paper"}],
)
def test_per_dpp_index_matches_per_dpp(params: dict) -> None:
    buf = samplers.make("per_dpp", CAP, D, seed=5, **params)
    idx = PERDPPIndexSampler(CAP, build_params("per_dpp", params), np.random.default_rng(5))
    obs, act, rew, nobs = _fill(buf, idx, 200)

    def td_of(slots: np.ndarray) -> np.ndarray:
        return np.abs(rew[slots].astype(np.float64)) + 0.1 * (slots % 7)

    def features(slots: np.ndarray) -> np.ndarray:
        return samplers.transition_features(obs[slots], act[slots], rew[slots], nobs[slots])

    for _ in range(5):
        batch = buf.sample(16, td_fn=lambda cand: td_of(cand.indices))
        slots, weights = idx.sample(16, features, td_of)
        np.testing.assert_array_equal(slots, batch.indices)
        np.testing.assert_allclose(weights, batch.weights, rtol=1e-6)
        td = td_of(slots)[::-1].copy()
        buf.update_priorities(batch.indices, td)
        idx.update(slots, td)
    assert idx.stats()["dpp_filled"] == buf.stats()["dpp_filled"]


def test_dpp_index_matches_dpp() -> None:
    buf = samplers.make("dpp", CAP, D, seed=2)
    obs, act, rew, nobs, term = _data(120)
    buf.add(obs, act, rew, nobs, term)
    idx = DPPIndexSampler(build_params("dpp", {}), np.random.default_rng(2))
    for _ in range(3):
        batch = buf.sample(16)
        slots, w = idx.sample(16, 120, lambda s: samplers.transition_features(obs[s], act[s], rew[s], nobs[s]))
        np.testing.assert_array_equal(slots, batch.indices)
        assert np.all(w == 1)


_LABER = {"laber": LaBERIndexSampler, "per_laber": PERLaBERIndexSampler}


@pytest.mark.parametrize(
    "name,params",
    [("laber", {}), ("laber", {"candidate_multiple": 2, "eps": 0.5}), ("per_laber", {}), ("per_laber", {"alpha": 1.0})],
)
def test_laber_index_matches_laber(name: str, params: dict) -> None:
    buf = samplers.make(name, CAP, D, seed=4, **params)
    idx = _LABER[name](CAP, build_params(name, params), np.random.default_rng(4))
    obs, act, rew, nobs, term = _data(450)
    slots = buf.add(obs, act, rew, nobs, term)  # wraps the ring
    idx.add(slots)
    stored = np.empty(CAP, np.float32)
    stored[slots[-CAP:]] = rew[-CAP:]

    def td_of(s: np.ndarray) -> np.ndarray:
        return np.abs(stored[s].astype(np.float64)) + 0.1 * (s % 7)

    td_rng = np.random.default_rng(8)
    above_one = False
    for _ in range(8):
        batch = buf.sample(16, td_fn=lambda cand: td_of(cand.indices))
        chosen, weights = idx.sample(16, td_of)
        np.testing.assert_array_equal(chosen, batch.indices)
        assert np.array_equal(weights.view(np.uint32), batch.weights.view(np.uint32))  # bit for bit
        np.testing.assert_array_equal(idx.candidate_rows, buf.group.sampler.candidate_rows[0])
        above_one |= bool(weights.max() > 1.0)
        td = td_rng.random(16) * 3
        assert idx.update(chosen, td) == buf.update_priorities(batch.indices, td)
    assert above_one  # LaBER's weights are not normalised by their maximum
    assert idx.samples == buf.stats()["samples"]
    if name == "per_laber":
        np.testing.assert_array_equal(idx.tree.sums, buf.sampler.tree.sums)
        assert idx.beta == buf.stats()["beta"] and idx.stats()["refreshed"] == buf.stats()["refreshed"]


@pytest.mark.parametrize("name", ["laber", "per_laber"])
def test_laber_index_state_round_trip_and_errors(name: str) -> None:
    params = build_params(name, {})
    a = _LABER[name](CAP, params, np.random.default_rng(0))
    with pytest.raises(ValueError, match="empty"):
        a.sample(4, lambda s: np.ones(s.shape[0]))
    a.add(np.arange(100))
    with pytest.raises(ValueError, match=rf"^{name} needs td_fn \(slots -> the candidates' \|TD\| \[K\]\)"):
        a.sample(8)
    with pytest.raises(ValueError, match="td_fn must return 32 values"):
        a.sample(8, lambda s: np.ones(3))
    with pytest.raises(ValueError, match="finite and >= 0"):
        a.sample(8, lambda s: -np.ones(s.shape[0]))
    with pytest.raises(ValueError, match="outside the filled part"):
        a.update(np.array([100]), np.array([1.0]))

    def td_of(s: np.ndarray) -> np.ndarray:
        return (s % 11) / 3.0

    a.sample(8, td_of)
    b = _LABER[name](CAP, params, np.random.default_rng(99))
    b.load_state_dict(a.state_dict())
    for _ in range(3):
        sa, wa = a.sample(16, td_of)
        sb, wb = b.sample(16, td_of)
        np.testing.assert_array_equal(sa, sb)
        np.testing.assert_array_equal(wa, wb)
    assert a.stats() == b.stats()


def test_state_round_trip_continues_identically() -> None:
    params = build_params("per", {})
    a = PERIndexSampler(CAP, params, np.random.default_rng(0))
    a.add(np.arange(100))
    a.update(np.arange(0, 100, 3), np.linspace(0, 4, 34))
    a.sample(8)
    b = PERIndexSampler(CAP, params, np.random.default_rng(99))
    b.load_state_dict(a.state_dict())
    for _ in range(3):
        sa, wa = a.sample(16)
        sb, wb = b.sample(16)
        np.testing.assert_array_equal(sa, sb)
        np.testing.assert_array_equal(wa, wb)


def test_bad_use_is_one_clear_error() -> None:
    idx = PERIndexSampler(10, build_params("per", {}), np.random.default_rng(0))
    with pytest.raises(ValueError, match="empty"):
        idx.sample(4)
    idx.add(np.arange(5))
    with pytest.raises(ValueError, match="outside the filled part"):
        idx.update(np.array([7]), np.array([1.0]))
    with pytest.raises(ValueError, match="finite"):
        idx.update(np.array([1]), np.array([np.nan]))
    with pytest.raises(ValueError, match=r"\[0, 10\)"):
        idx.add(np.array([10]))
    dpp = PERDPPIndexSampler(10, build_params("per_dpp", {}), np.random.default_rng(0))
    dpp.add(np.arange(8))
    with pytest.raises(ValueError, match="refresh='chosen'"):
        dpp.sample(4, lambda s: np.zeros((len(s), 2)))


def test_a_priority_that_would_overflow_the_sum_tree_is_refused_as_per_refuses_it() -> None:
    """With alpha = 2 a finite |TD| of 1e160 is a priority of 1e320 (inf): the adapters' index sampler refuses it
    with per's message and keeps every priority as it was."""
    from perdpp.samplers.index_sampler import PERIndexSampler
    from perdpp.samplers.per import PERParams

    s = PERIndexSampler(8, PERParams(alpha=2.0), np.random.default_rng(0))
    s.add(np.arange(4))
    before = s.priorities(np.arange(4)).copy()
    with pytest.raises(ValueError, match="would overflow the sum tree .* the TD errors have diverged"):
        s.update(np.array([0]), np.array([1e160]))
    np.testing.assert_array_equal(s.priorities(np.arange(4)), before)
