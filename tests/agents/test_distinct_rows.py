"""Distinct input rows of a grouped batch; a learner whose candidate pass runs on them equals one that does not."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp.agents import learner as learner_mod
from perdpp.agents.config import AgentConfig
from perdpp.agents.distinct_rows import distinct_rows
from perdpp.agents.learner import Learner

from candidate_batches import ACTIONS, OBS, candidates, rows_of, storage

# Values whose bit patterns differ although some compare equal (0.0 and -0.0) or never compare equal (NaN).
_SPECIAL = np.array([0.0, -0.0, 1.0, np.nan, -np.nan, np.inf, 1e-45], np.float32)


def _naive(x: np.ndarray) -> tuple[list[list[bytes]], np.ndarray]:
    """Per seed, the distinct rows' bytes in order of first occurrence, and each row's position among them."""
    where = np.empty(x.shape[:2], np.int64)
    seen_all = []
    for s in range(x.shape[0]):
        seen: dict[bytes, int] = {}
        for j in range(x.shape[1]):
            where[s, j] = seen.setdefault(x[s, j].tobytes(), len(seen))
        seen_all.append(list(seen))
    return seen_all, where


@settings(max_examples=60, deadline=None)
@given(
    seeds=st.integers(1, 4),
    k=st.integers(1, 130),
    d=st.integers(1, 12),
    pool=st.integers(1, 40),
    block=st.sampled_from([1, 4, 16]),
    special=st.booleans(),
    seed=st.integers(0, 2**31 - 1),
)
def test_rows_and_positions_equal_a_dictionary_of_row_bytes(
    seeds: int, k: int, d: int, pool: int, block: int, special: bool, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    base = rng.standard_normal((pool, d)).astype(np.float32)
    if special:
        base[rng.random((pool, d)) < 0.3] = rng.choice(_SPECIAL)
    x = np.ascontiguousarray(base[rng.integers(0, pool, (seeds, k))])
    rows, where = distinct_rows(x, block)
    want_rows, want_where = _naive(x)
    most = max(len(r) for r in want_rows)
    assert rows.shape == (seeds, max(block, -(-most // block) * block), d) and rows.dtype == np.float32
    np.testing.assert_array_equal(where, want_where)
    for s in range(seeds):
        got = [rows[s, i].tobytes() for i in range(len(want_rows[s]))]
        assert got == want_rows[s]
        for i in range(len(want_rows[s]), rows.shape[1]):  # padding: copies of the seed's first row
            assert rows[s, i].tobytes() == x[s, 0].tobytes()
    # Reading back through ``where`` gives every row bit for bit.
    back = np.take_along_axis(rows, where[:, :, None], axis=1)
    assert back.tobytes() == x.tobytes()


def _train_pair(first: Learner, second: Learner, steps: int, states: int) -> None:
    """TD passes and updates on the same candidates; every result equal bit for bit."""
    s, k, b, slots = len(first.seeds), 128, 32, 200
    store = [storage(slots, seed, states) for seed in range(s)]
    rng = np.random.default_rng(5)
    for _ in range(steps):
        cand = candidates(store, rng.integers(0, slots, (s, k)))
        assert np.array_equal(first.td_errors(cand), second.td_errors(cand))
        rows = np.stack([rng.choice(k, size=b, replace=False) for _ in range(s)])
        chosen = rows_of(cand, rows)
        assert np.array_equal(first.update(chosen, rows), second.update(chosen, rows))
    assert torch.equal(first.both, second.both) and np.array_equal(first.last_loss, second.last_loss)


@pytest.mark.parametrize("double", [False, True])
@pytest.mark.parametrize("states", [6, 30, 90])
def test_a_learner_with_distinct_row_passes_equals_one_without(double: bool, states: int) -> None:
    cfg = AgentConfig(double=double, target_period=4)
    fast, plain = Learner(cfg, [0, 1, 2], OBS, ACTIONS), Learner(cfg, [0, 1, 2], OBS, ACTIONS, shortcuts=False)
    _train_pair(fast, plain, 10, states)


def test_the_candidate_pass_runs_on_the_distinct_observations(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[int] = []
    real = learner_mod.distinct_rows

    def spy(x: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray]:
        rows, where = real(x, block)
        seen.append(rows.shape[1])
        return rows, where

    monkeypatch.setattr(learner_mod, "distinct_rows", spy)
    fast, plain = (
        Learner(AgentConfig(), [0, 1], OBS, ACTIONS),
        Learner(AgentConfig(), [0, 1], OBS, ACTIONS, shortcuts=False),
    )
    _train_pair(fast, plain, 3, 6)
    assert seen and max(seen) <= 6  # six states: at most six distinct observations per seed
