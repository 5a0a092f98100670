"""One PER contract, checked on every path: ``per``, ``per_rank``, ``per_laber``, ``per_dpp``, each behind the suite's
own buffer, the Stable-Baselines3 buffers and the TorchRL samplers (a real ``TensorDictReplayBuffer``).

Every test runs through the small interface of :mod:`per_paths` (add, sample, update, read), so a property holds
on every path or the test says where and why it takes another form:

* sampling frequency: ``per`` by ``p ** alpha``, ``per_rank`` by ``rank ** -alpha``; ``per_laber`` and ``per_dpp``
  subsample refreshed candidates, so their stage one (the candidates their TD function is given) is checked
  against ``p ** alpha``; ``per_laber``'s stage two against LaBER's ``|TD| + eps`` given those candidates.
  ``per_dpp``'s stage two is a greedy DPP MAP, which has no closed-form marginal: only that it keeps distinct
  candidates is checked here (its weights' correction is ``test_sampler_per_dpp_weights.py``'s).
* IS weights: Schaul et al.'s ``(N P(i)) ** -beta / max`` for ``per``, ``per_rank`` and ``per_dpp`` with
  ``weights="paper"``; LaBER's ``mean(p) / p_i`` for ``per_laber``. ``per_dpp``'s default ``inclusion`` weights
  are not max-normalised (they may exceed 1): only their type and sign are checked here.
  Weights are float32 on every path (the ``Batch`` field and the adapters' documented type), computed in float64
  and rounded once; in (0, 1] where the rule max-normalises.
* overflow and drift do not apply to ``per_rank``, which sums nothing: there huge keys are accepted and the
  rank order is checked against a fresh sort instead.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from per_paths import CANDIDATE_RULES, FLAVOURS, RULES, Path, expected_priority, expected_probability
from scipy.stats import chisquare

from perdpp.samplers.sum_tree import SumTree

ALPHA, EPS, BETA0, BETA_STEPS = 0.7, 1e-3, 0.4, 4
COMMON = dict(alpha=ALPHA, eps=EPS, beta0=BETA0, beta_steps=BETA_STEPS)
#: td of a fixed buffer of ten: distinct values (ranks without ties) and a zero (priority eps ** alpha).
TD10 = np.array([0.1, 2.0, 0.5, 0.0, 1.0, 3.0, 0.2, 0.7, 1.5, 0.05])
PATHS = [pytest.param(r, f, id=f"{r}-{f}") for r in RULES for f in FLAVOURS]
SUMMING = [p for p in PATHS if p.values[0] != "per_rank"]
RANK = [p for p in PATHS if p.values[0] == "per_rank"]
CANDIDATE = [p for p in PATHS if p.values[0] in CANDIDATE_RULES]
#: Paths whose weights are Schaul et al.'s, max-normalised (``per_dpp`` with ``weights="paper"``).
SCHAUL = [p for p in PATHS if p.values[0] in ("per", "per_rank", "per_dpp")]


def make(rule: str, flavour: str, capacity: int, seed: int = 0, **params) -> Path:
    return Path(rule, flavour, capacity, seed=seed, **{**COMMON, **params})


def filled(rule: str, flavour: str, td: np.ndarray, capacity: int | None = None, **params) -> Path:
    """A path holding ``len(td)`` items whose priorities are set from ``td``; the TD function returns ``td`` too,
    so a candidate refresh leaves the priorities as they are."""
    n = len(td)
    path = make(rule, flavour, capacity or n, **params)
    path.add(n)
    path.update(np.arange(n), td)
    path.td_table[:n] = td
    return path


def beta_at(call: int) -> float:
    return BETA0 + (1.0 - BETA0) * min(1.0, call / BETA_STEPS)


def assert_same_state(before: dict, after: dict) -> None:
    assert before.keys() == after.keys()
    for key in before:
        np.testing.assert_array_equal(after[key], before[key], err_msg=key)


# sampling frequency -------------------------------------------------------------


@pytest.mark.parametrize(("rule", "flavour"), [p for p in PATHS if p.values[0] in ("per", "per_rank")])
def test_draws_follow_p_to_the_alpha_or_rank_to_the_minus_alpha(rule: str, flavour: str) -> None:
    path = filled(rule, flavour, TD10, seed=3)
    counts = np.zeros(TD10.size)
    calls, b = 1000, 7
    for _ in range(calls):
        idx, _ = path.sample(b)
        np.add.at(counts, idx, 1)
    want = expected_probability(rule, TD10, ALPHA, EPS) * calls * b
    # Stratified draws spread less than independent ones, so the test is conservative; alpha ** 2 in place of
    # alpha gives p-values below 1e-30 here.
    assert chisquare(counts, want).pvalue > 1e-3, (counts, want)


@pytest.mark.parametrize(("rule", "flavour"), CANDIDATE)
def test_candidate_rules_stage_one_follows_p_to_the_alpha(rule: str, flavour: str) -> None:
    """The candidates a candidate rule hands its TD function are its stratified PER draws (stage one)."""
    path = filled(rule, flavour, TD10, seed=4)
    stored = path.priorities()
    calls, b = 600, 4
    stage_two = np.zeros(TD10.size)
    want_two = np.zeros(TD10.size)
    for _ in range(calls):
        idx, w = path.sample(b)
        cand = path.candidates[-1]
        assert cand.size == 4 * b  # K = candidate_multiple B, duplicates included
        assert np.isin(idx, cand).all()  # the batch is made of the scored candidates
        if rule == "per_dpp":
            assert np.unique(idx).size == b
            continue
        # per_laber's stage two: B draws from the candidates with probability |TD| + eps, weights mean(p) / p_i.
        p = TD10[cand] + EPS
        np.testing.assert_allclose(w, p.mean() / (TD10[idx] + EPS), rtol=1e-6)
        np.add.at(stage_two, idx, 1)
        np.add.at(want_two, cand, b * p / p.sum())
    np.testing.assert_array_equal(path.priorities(), stored)  # the refresh wrote the same priorities back
    counts = np.bincount(np.concatenate(path.candidates), minlength=TD10.size)
    want = expected_probability(rule, TD10, ALPHA, EPS) * counts.sum()
    assert chisquare(counts, want).pvalue > 1e-3, (counts, want)
    if rule == "per_laber":
        assert chisquare(stage_two, want_two).pvalue > 1e-3, (stage_two, want_two)


# IS weights ---------------------------------------------------------------------


@pytest.mark.parametrize("norm", ["buffer", "batch"])
@pytest.mark.parametrize(("rule", "flavour"), SCHAUL)
def test_weights_are_schaul_normalised_by_the_maximum(rule: str, flavour: str, norm: str) -> None:
    n = 20
    td = np.random.default_rng(5).exponential(size=n)
    path = filled(rule, flavour, td, capacity=24, weight_norm=norm, weights="paper")  # 4 slots never written
    prob = expected_probability(rule, td, ALPHA, EPS)
    for call in range(6):  # beta anneals from beta0 to 1 over beta_steps calls
        idx, w = path.sample(8)
        assert w.dtype == np.float32 and (w > 0).all() and (w <= 1).all()
        beta = beta_at(call)
        raw = (n * prob[idx]) ** -beta
        top = (n * prob.min()) ** -beta if norm == "buffer" else raw.max()
        np.testing.assert_allclose(w, raw / top, rtol=2e-6, err_msg=f"call {call}")


@pytest.mark.parametrize(("rule", "flavour"), [p for p in PATHS if p.values[0] == "per_dpp"])
def test_per_dpp_inclusion_weights_are_positive_float32(rule: str, flavour: str) -> None:
    path = filled(rule, flavour, TD10, seed=1)
    for _ in range(5):
        _, w = path.sample(4)
        assert w.dtype == np.float32 and np.isfinite(w).all() and (w > 0).all()


# stored priorities --------------------------------------------------------------


@pytest.mark.parametrize(("rule", "flavour"), PATHS)
def test_new_items_enter_at_the_running_maximum_and_alpha_is_applied_once(rule: str, flavour: str) -> None:
    path = make(rule, flavour, 16)
    path.add(6)
    np.testing.assert_array_equal(path.priorities(), 1.0)  # the initial maximum
    td = np.array([0.5, 5.0, 0.2, 0.0, 1.0, 2.0])
    path.update(np.arange(6), td)
    stored = expected_priority(rule, td, ALPHA, EPS)
    # (|td| + eps) ** alpha exactly once (per_rank: |td| itself): within the pow's few ulp, far from a second alpha.
    np.testing.assert_allclose(path.priorities(), stored, rtol=1e-13, atol=0)
    path.update(np.array([1]), np.array([0.1]))  # the largest priority goes down; the running maximum stays
    path.add(2)
    np.testing.assert_allclose(path.priorities()[6:], stored[1], rtol=1e-13)
    assert path.max_priority == pytest.approx(stored[1], rel=1e-13)


@pytest.mark.parametrize(("rule", "flavour"), PATHS)
def test_overwriting_a_slot_replaces_its_priority(rule: str, flavour: str) -> None:
    path = make(rule, flavour, 8)
    path.add(8)
    td = np.array([4.0, 0.3, 0.2, 0.6, 0.1, 0.8, 0.5, 0.7])
    path.update(np.arange(8), td)
    path.update(np.array([0]), np.array([0.05]))  # slot 0 low, the running maximum stays 4's
    slots = path.add(2)  # the ring wraps: slots 0 and 1 hold new items
    np.testing.assert_array_equal(slots, [0, 1])
    want = expected_priority(rule, np.r_[0.05, td[1:]], ALPHA, EPS)
    want[:2] = expected_priority(rule, np.array([4.0]), ALPHA, EPS)[0]
    np.testing.assert_allclose(path.priorities(), want, rtol=1e-13)
    if rule == "per_rank":
        keys = path.priorities()
        np.testing.assert_array_equal(path.rank_order(), np.lexsort((np.arange(8), -keys)))
    else:
        assert path.tree.total()[0] == pytest.approx(math.fsum(path.priorities()), rel=1e-14)


# bad TD errors ------------------------------------------------------------------


@pytest.mark.parametrize("bad", [-1.0, np.nan, np.inf], ids=["minus-one", "nan", "inf"])
@pytest.mark.parametrize(("rule", "flavour"), PATHS)
def test_bad_td_is_one_clear_error_and_changes_nothing(rule: str, flavour: str, bad: float) -> None:
    path = filled(rule, flavour, TD10)
    before = path.state()
    with pytest.raises(ValueError, match=rf"td_errors must be finite and >= 0 .*got .*{bad!r}"):
        path.update(np.array([2, 5, 7]), np.array([0.3, bad, 0.4]))
    assert_same_state(before, path.state())
    path.update(np.array([2]), np.array([0.0]))  # zero is valid: the smallest priority, eps ** alpha
    assert path.priorities()[2] == pytest.approx(expected_priority(rule, np.zeros(1), ALPHA, EPS)[0], rel=1e-13)


@pytest.mark.parametrize("bad", [-1.0, np.nan, np.inf], ids=["minus-one", "nan", "inf"])
@pytest.mark.parametrize(("rule", "flavour"), CANDIDATE)
def test_bad_candidate_td_is_refused_before_any_priority_changes(rule: str, flavour: str, bad: float) -> None:
    """The candidate rules refresh priorities inside ``sample``: a bad TD there is refused as an update's is.

    Slot 5 holds more than a stratum of the total (P > 1 / K), so every stratified draw of K makes it a candidate.
    What the refused call leaves behind is the priorities; its draw has counted (the beta schedule and the
    generator moved on), on every path alike."""
    path = filled(rule, flavour, TD10)
    assert expected_probability(rule, TD10, ALPHA, EPS)[5] > 1 / 16
    path.td_table[5] = bad
    path.td_table[:5] = 9.0  # the other candidates' new values, which must not be written either
    before = path.state()
    with pytest.raises(ValueError, match=rf"td_errors must be finite and >= 0 .*got .*{bad!r}"):
        path.sample(4)
    assert 5 in path.candidates[-1]
    after = path.state()
    for key in ("tree.sums", "tree.mins", "max_prio"):
        np.testing.assert_array_equal(after[key], before[key], err_msg=key)


@pytest.mark.parametrize(("rule", "flavour"), PATHS)
def test_a_negative_td_is_named_negative_even_when_its_magnitude_would_overflow(rule: str, flavour: str) -> None:
    path = filled(rule, flavour, TD10, alpha=1.0)
    before = path.state()
    with pytest.raises(ValueError, match=r"td_errors must be finite and >= 0 .*-1e\+308"):
        path.update(np.array([4]), np.array([-1e308]))
    assert_same_state(before, path.state())


@settings(deadline=None, max_examples=25, database=None)
@given(data=st.data())
@pytest.mark.parametrize(("rule", "flavour"), PATHS)
def test_an_update_is_applied_exactly_or_refused_whole(rule: str, flavour: str, data) -> None:
    path = make(rule, flavour, 8, seed=2)
    path.add(8)
    special = st.sampled_from([0.0, -0.0, -1.0, -1e-300, np.nan, np.inf, -np.inf])
    values = st.one_of(st.floats(0.0, 1e6), special)
    m = data.draw(st.integers(1, 6))
    slots = np.array(data.draw(st.lists(st.integers(0, 7), min_size=m, max_size=m)), dtype=np.int64)
    td = np.array(data.draw(st.lists(values, min_size=m, max_size=m)), dtype=np.float64)
    before = path.state()
    prio = path.priorities()
    if not (np.isfinite(td) & (td >= 0)).all():
        with pytest.raises(ValueError, match="td_errors must be finite and >= 0"):
            path.update(slots, td)
        assert_same_state(before, path.state())
        return
    path.update(slots, td)
    for s, v in zip(slots, td):  # a slot given twice keeps its last value
        prio[s] = expected_priority(rule, np.array([v]), ALPHA, EPS)[0]
    np.testing.assert_allclose(path.priorities(), prio, rtol=1e-13)


# overflow -----------------------------------------------------------------------


@pytest.mark.parametrize(("alpha", "td", "shown"), [(1.0, 1e308, r"1e\+308"), (2.0, 1e160, "inf")])
@pytest.mark.parametrize(("rule", "flavour"), SUMMING)
def test_a_priority_the_sum_tree_cannot_hold_is_refused(
    rule: str, flavour: str, alpha: float, td: float, shown: str
) -> None:
    """Refused whole, with the priority the td would have had (not the stored pow's, which saturates near 8e307)."""
    path = filled(rule, flavour, TD10[:8], alpha=alpha)
    before = path.state()
    with pytest.raises(ValueError, match=rf"gives priority {shown}, which would overflow the sum tree"):
        path.update(np.array([1, 2]), np.array([0.5, td]))
    assert_same_state(before, path.state())
    # Every slot just under the limit: accepted, and the total stays finite.
    limit = float(np.finfo(np.float64).max) / (2.0 * 8)
    path.update(np.arange(8), np.full(8, (0.99 * limit) ** (1.0 / alpha)))
    total = path.tree.total()[0]
    assert np.isfinite(total) and total == pytest.approx(math.fsum(path.priorities()), rel=1e-14)
    idx, w = path.sample(4)
    assert np.unique(idx).size > 1 and np.isfinite(w).all()


@pytest.mark.parametrize(("rule", "flavour"), SUMMING)
def test_an_infinite_priority_is_refused_at_capacity_one(rule: str, flavour: str) -> None:
    path = filled(rule, flavour, np.array([0.5]), alpha=2.0)
    with pytest.raises(ValueError, match="would overflow the sum tree"):
        path.update(np.array([0]), np.array([1e160]))  # (1e160 + eps) ** 2 = inf


@pytest.mark.parametrize(("rule", "flavour"), CANDIDATE)
def test_a_refreshed_priority_the_sum_tree_cannot_hold_is_refused(rule: str, flavour: str) -> None:
    path = filled(rule, flavour, TD10[:8], alpha=1.0)
    path.td_table[:] = 1e308
    before = path.state()
    with pytest.raises(ValueError, match="would overflow the sum tree"):
        path.sample(2)
    for key in ("tree.sums", "tree.mins", "max_prio"):
        np.testing.assert_array_equal(path.state()[key], before[key], err_msg=key)


@pytest.mark.parametrize(("rule", "flavour"), RANK)
def test_per_rank_sums_nothing_so_huge_keys_are_valid(rule: str, flavour: str) -> None:
    path = filled(rule, flavour, TD10[:8], alpha=1.0)
    path.update(np.array([6]), np.array([1e308]))
    assert path.priorities()[6] == 1e308 and path.rank_order()[0] == 6
    idx, w = path.sample(8)
    assert idx[0] == 6 and np.isfinite(w).all() and (w > 0).all()


# float drift --------------------------------------------------------------------

DRIFT_CAPACITY, DRIFT_BATCHES, DRIFT_BATCH = 4096, 1000, 1000  # 10 ** 6 updates


@pytest.mark.parametrize(("rule", "flavour"), PATHS)
def test_a_million_updates_leave_no_drift(rule: str, flavour: str) -> None:
    """The sum tree recomputes every node from its children (``samplers/sum_tree.py``): after 10 ** 6 updates it
    is the tree a fresh build of its leaves gives, bit for bit, and its total is the leaves' exact sum to round-off.
    ``per_rank`` keeps an order instead: it must still be the sort of its keys."""
    path = make(rule, flavour, DRIFT_CAPACITY)
    path.add(DRIFT_CAPACITY)
    rng = np.random.default_rng(8)
    last = np.ones(DRIFT_CAPACITY)
    for _ in range(DRIFT_BATCHES):
        slots = rng.choice(DRIFT_CAPACITY, DRIFT_BATCH, replace=False)
        td = 10.0 ** rng.uniform(-6, 6, DRIFT_BATCH)  # twelve decades: the worst case for round-off
        path.update(slots, td)
        last[slots] = td
    leaves = path.priorities()
    np.testing.assert_allclose(leaves, expected_priority(rule, last, ALPHA, EPS), rtol=1e-13)
    if rule == "per_rank":
        np.testing.assert_array_equal(path.rank_order(), np.lexsort((np.arange(DRIFT_CAPACITY), -leaves)))
        return
    fresh = SumTree(1, DRIFT_CAPACITY)
    fresh.set(np.zeros(DRIFT_CAPACITY, np.int64), np.arange(DRIFT_CAPACITY), leaves)
    tree = path.tree
    np.testing.assert_array_equal(tree.sums, fresh.sums)
    np.testing.assert_array_equal(tree.mins[:, : tree.offsets[tree.depth]], fresh.mins[:, : tree.offsets[tree.depth]])
    assert tree.total()[0] == pytest.approx(math.fsum(leaves), rel=1e-13)
    assert tree.min()[0] == leaves.min()


# fewer items than the batch -----------------------------------------------------


@pytest.mark.parametrize(("rule", "flavour"), PATHS)
def test_fewer_items_than_the_batch_is_the_same_on_every_path(rule: str, flavour: str) -> None:
    """Once an item is stored every path gives a whole batch, as a uniform replay buffer does: ``per``,
    ``per_rank`` and ``per_laber`` draw with replacement; ``per_dpp`` keeps every stored item (it cannot keep
    more distinct ones) and its shortfall rule fills the rest. An empty buffer is refused."""
    path = make(rule, flavour, 16)
    with pytest.raises(ValueError, match="empty buffer"):
        path.sample(4)
    path.add(3)
    idx, w = path.sample(8)
    assert idx.shape == (8,) and set(idx.tolist()) <= {0, 1, 2} and (w > 0).all() and np.isfinite(w).all()
    if rule == "per_dpp":
        assert set(idx.tolist()) == {0, 1, 2}  # all three kept before any repeat
        idx, _ = path.sample(3)
        np.testing.assert_array_equal(np.sort(idx), [0, 1, 2])


# seeding ------------------------------------------------------------------------


def _run(rule: str, flavour: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A fixed sequence of adds, samples and updates (the ring wraps); every draw's slots and weights."""
    path = make(rule, flavour, 24, seed=seed)
    path.td_table[:] = 0.1 + np.arange(24) % 5
    path.add(20)
    idx_out, w_out = [], []
    for step in range(4):
        idx, w = path.sample(6)
        idx_out.append(idx)
        w_out.append(w)
        path.update(idx, 0.2 + (idx * 7 + step) % 11 / 3.0)
        path.add(3)
    return np.concatenate(idx_out), np.concatenate(w_out)


@pytest.mark.parametrize("rule", RULES)
def test_same_seed_same_draws_on_every_path(rule: str) -> None:
    """Two samplers built with one seed and fed the same calls draw the same slots with the same weights, whichever
    front end holds them; another seed draws others."""
    runs = {flavour: _run(rule, flavour, seed=7) for flavour in FLAVOURS}
    for flavour in FLAVOURS:
        again = _run(rule, flavour, seed=7)
        np.testing.assert_array_equal(again[0], runs[flavour][0], err_msg=flavour)
        np.testing.assert_array_equal(again[1], runs[flavour][1], err_msg=flavour)
        np.testing.assert_array_equal(runs[flavour][0], runs["native"][0], err_msg=f"{flavour} vs native")
        np.testing.assert_array_equal(runs[flavour][1], runs["native"][1], err_msg=f"{flavour} vs native")
    assert not np.array_equal(_run(rule, "native", seed=8)[0], runs["native"][0])
