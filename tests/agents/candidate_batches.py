"""Grouped candidate batches for the learner's candidate-pass tests: per-seed slot storages and ``[S, K]`` draws."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

OBS, ACTIONS = 10, 8


def storage(slots: int, seed: int, states: int | None = None) -> SimpleNamespace:
    """One seed's slots; with ``states``, their observations repeat ``states`` distinct ones, as in a small maze."""
    rng = np.random.default_rng(seed)
    if states is None:
        obs, next_obs = rng.random((slots, OBS), dtype=np.float32), rng.random((slots, OBS), dtype=np.float32)
    else:
        grid = rng.random((states, OBS), dtype=np.float32)
        obs, next_obs = grid[rng.integers(0, states, slots)], grid[rng.integers(0, states, slots)]
    return SimpleNamespace(
        obs=obs,
        next_obs=next_obs,
        actions=rng.integers(0, ACTIONS, slots),
        rewards=rng.normal(size=slots).astype(np.float32),
        steps=rng.integers(1, 4, slots).astype(np.int32),
        terminated=rng.random(slots) < 0.2,
        gen=np.zeros(slots, np.int64),
    )


def candidates(store: list[SimpleNamespace], idx: np.ndarray) -> SimpleNamespace:
    """A grouped candidate batch ``[S, K]`` of slots ``idx`` of each seed's storage, as a sampler returns it."""

    def field(name: str) -> np.ndarray:
        return np.ascontiguousarray(np.stack([getattr(st, name)[i] for st, i in zip(store, idx)]))

    rng = np.random.default_rng(int(idx.sum()))
    return SimpleNamespace(
        indices=idx,
        generations=field("gen"),
        obs=field("obs"),
        next_obs=field("next_obs"),
        actions=field("actions"),
        rewards=field("rewards"),
        steps=field("steps"),
        terminated=field("terminated"),
        weights=rng.random(idx.shape, dtype=np.float32),
    )


def rows_of(cand: SimpleNamespace, rows: np.ndarray) -> SimpleNamespace:
    """The batch made of candidate rows ``rows`` [S, B] (positions along the K axis)."""
    return SimpleNamespace(
        **{
            k: np.ascontiguousarray(np.take_along_axis(v, rows.reshape(rows.shape + (1,) * (v.ndim - 2)), axis=1))
            for k, v in vars(cand).items()
        }
    )
