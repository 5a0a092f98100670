"""per_dpp's importance weights: the inclusion correction against a numpy reference, and by simulation.

The simulation is the one the correction is judged by: fixed priorities, N = 200, B = 16, K = 64,
beta = 1, 2000 calls. With beta = 1 an exact correction makes every transition's IS-weighted
number of inclusions equal in expectation; what is left is the noise of the draws. The
coefficient of variation of those totals over the transitions measures both.
"""

from __future__ import annotations

import numpy as np
import pytest

from perdpp import samplers
from perdpp.samplers.per_dpp import INCLUSION_PRIOR


def _candidate_probability(leaves: np.ndarray, k: int) -> np.ndarray:
    """P(slot drawn at least once) by K stratified draws over ``leaves``, by the interval overlaps."""
    seg = leaves.sum() / k
    lo = np.concatenate([[0.0], np.cumsum(leaves)[:-1]]) / seg
    hi = lo + leaves / seg
    out = np.empty(len(leaves))
    for j in range(len(leaves)):
        miss, a = 1.0, lo[j]
        while a < hi[j]:
            end = min(hi[j], np.floor(a) + 1.0)
            miss *= 1.0 - (end - a)
            a = end
        out[j] = 1.0 - miss
    return np.clip(out, 0.0, 1.0)


def _buffer(name: str, seed: int, n: int = 200, **params) -> samplers.ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = samplers.make(name, n, (4,), seed=seed, **params)
    buf.add(
        rng.normal(size=(n, 4)), rng.integers(0, 4, n), rng.normal(size=n), rng.normal(size=(n, 4)), np.zeros(n, bool)
    )
    buf.update_priorities(np.arange(n), rng.exponential(size=n))
    return buf


def test_inclusion_weights_equal_the_numpy_reference_over_many_calls():
    buf = _buffer("per_dpp", 3, beta0=0.7)
    sp = buf.sampler
    b, k = 16, 64
    cands = []
    fn = lambda c: (cands.append(c.indices.copy()), np.abs(c.rewards).astype(np.float64) + 0.1)[1]  # noqa: E731
    for _ in range(30):
        leaves = sp.tree.leaves(0)[:200].copy()
        cand_before, kept_before = sp.cand_count[0].copy(), sp.kept_count[0].copy()
        batch = buf.sample(b, td_fn=fn)
        beta = sp.beta
        rows = sp.candidate_rows[0]
        c = _candidate_probability(leaves, k)[cands[-1][rows]]
        r = (kept_before[batch.indices] + INCLUSION_PRIOR * b / k) / (cand_before[batch.indices] + INCLUSION_PRIOR)
        p_min = min(leaves.min(), leaves[batch.indices].min())
        ref = (c * r * leaves.sum() / (b * p_min)) ** -beta
        np.testing.assert_allclose(batch.weights, ref.astype(np.float32), rtol=2e-6)
        # The counts then take this call: each distinct candidate once, each row once.
        np.testing.assert_array_equal(sp.cand_count[0] - cand_before, np.isin(np.arange(200), cands[-1]))
        np.testing.assert_array_equal(sp.kept_count[0] - kept_before, np.bincount(batch.indices, minlength=200))
        buf.update_priorities(batch, np.abs(batch.rewards) + 0.2)


def test_a_written_slot_restarts_its_counts():
    buf = _buffer("per_dpp", 0, refresh="chosen")
    for _ in range(5):
        buf.sample(16)
    sp = buf.sampler
    assert sp.cand_count[0, :3].sum() > 0
    buf.add(np.zeros((3, 4)), np.zeros(3, int), np.zeros(3), np.zeros((3, 4)), np.zeros(3, bool))  # slots 0-2
    assert sp.cand_count[0, :3].tolist() == [0, 0, 0] and sp.kept_count[0, :3].tolist() == [0, 0, 0]


def _corrected_cv(name: str, seed: int, calls: int = 2000, **params) -> float:
    extra = {"refresh": "chosen"} if name == "per_dpp" else {}
    buf = _buffer(name, seed, beta0=1.0, **extra, **params)
    total = np.zeros(200)
    for _ in range(calls):
        batch = buf.sample(16)
        np.add.at(total, batch.indices, batch.weights.astype(np.float64))
    return float(total.std() / total.mean())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_inclusion_weights_correct_the_selection(seed: int) -> None:
    per = _corrected_cv("per", seed)
    paper = _corrected_cv("per_dpp", seed, weights="paper")
    inclusion = _corrected_cv("per_dpp", seed, weights="inclusion")
    assert paper > 5 * per  # the stage-one weights leave the selection uncorrected
    assert inclusion < 2.25 * per
    assert inclusion < 0.25 * paper
