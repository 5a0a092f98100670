"""LaBER's subsample against a plain numpy reference, its distribution and unbiasedness; laber and per_laber."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp import samplers
from perdpp.samplers.laber import subsample


def _reference(td: np.ndarray, eps: float, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse CDF of ``td + eps`` by numpy: the first candidate whose running sum exceeds ``u * total``."""
    p = td + eps
    cum = np.cumsum(p, axis=1)
    pos = np.stack([np.searchsorted(cum[s], u[s] * cum[s, -1], side="right") for s in range(td.shape[0])])
    w = (cum[:, -1:] / td.shape[1]) / np.take_along_axis(p, pos, axis=1)
    return pos, w.astype(np.float32)


@settings(deadline=None, max_examples=60)
@given(
    groups=st.integers(1, 3),
    k=st.integers(1, 40),
    b=st.integers(1, 20),
    zeros=st.booleans(),
    seed=st.integers(0, 2**31 - 1),
)
def test_subsample_equals_the_numpy_reference(groups: int, k: int, b: int, zeros: bool, seed: int) -> None:
    rng = np.random.default_rng(seed)
    td = rng.exponential(size=(groups, k)) * 10.0 ** rng.integers(-3, 3, (groups, 1))
    if zeros:
        td[rng.random((groups, k)) < 0.5] = 0.0
    u = rng.random((groups, b))
    pos, w = subsample(td, 1e-6, u)
    ref_pos, ref_w = _reference(td, 1e-6, u)
    np.testing.assert_array_equal(pos, ref_pos)
    assert np.array_equal(w.view(np.uint32), ref_w.view(np.uint32))


def test_draws_follow_the_priorities_and_the_weights_are_unbiased() -> None:
    rng = np.random.default_rng(0)
    td = rng.exponential(size=(1, 16))
    g = rng.normal(size=16)  # a per-candidate "gradient"
    pos, w = subsample(td, 1e-6, rng.random((1, 200_000)))
    freq = np.bincount(pos[0], minlength=16) / pos.size
    np.testing.assert_allclose(freq, (td[0] + 1e-6) / (td[0] + 1e-6).sum(), atol=3e-3)
    estimate = float(np.mean(w[0] * g[pos[0]]))  # E[w_i g_i] under the draw = mean over the candidates
    assert abs(estimate - g.mean()) < 0.02


def test_equal_priorities_give_weights_of_one() -> None:
    _, w = subsample(np.full((2, 8), 0.5), 1e-6, np.random.default_rng(1).random((2, 5)))
    np.testing.assert_allclose(w, 1.0, rtol=1e-6)


def _filled(name: str, **params: object) -> samplers.ReplayBuffer:
    buf = samplers.make(name, capacity=500, obs_shape=(3,), seed=3, num_actions=4, **params)
    rng = np.random.default_rng(0)
    obs = rng.random((300, 3), dtype=np.float32)
    buf.add(obs[:-1], rng.integers(0, 4, 299), rng.random(299, dtype=np.float32), obs[1:], np.zeros(299, bool))
    return buf


@pytest.mark.parametrize("name", ["laber", "per_laber"])
def test_the_batch_is_made_of_the_candidates_the_learner_scored(name: str) -> None:
    buf = _filled(name, candidate_multiple=4)
    seen: list[np.ndarray] = []

    def td_fn(cand: samplers.Batch) -> np.ndarray:
        seen.append(cand.indices.copy())
        return np.abs(cand.rewards - 0.5).astype(np.float64)

    b = buf.sample(8, td_fn=td_fn)
    (cand,) = seen
    assert cand.shape == (32,)
    rows = buf.group.sampler.candidate_rows
    np.testing.assert_array_equal(cand[rows[0]], b.indices)  # the learner may reuse its candidate pass
    if name == "per_laber":  # the candidates' priorities are their fresh |TD|, as per_dpp refreshes them
        p = buf.group.sampler.params
        td = np.abs(buf.group.storage.gather(cand[None]).rewards[0] - 0.5).astype(np.float64)
        np.testing.assert_allclose(buf.group.sampler.priorities(cand[None])[0], (td + p.eps) ** p.alpha, rtol=1e-12)


@pytest.mark.parametrize("name", ["laber", "per_laber"])
def test_without_td_fn_one_line_says_what_is_needed(name: str) -> None:
    with pytest.raises(ValueError, match=f"^{name} needs td_fn"):
        _filled(name).sample(8)
