"""Inputs a caller can get wrong: each is one ValueError naming what is wrong, and nothing is stored."""

from __future__ import annotations

import numpy as np
import pytest

from perdpp import samplers
from perdpp.samplers.greedy_map import greedy_map

OBS = np.zeros(3, dtype=np.float32)


def _filled(name: str = "per", n: int = 8, **params: object) -> samplers.ReplayBuffer:
    buf = samplers.make(name, 16, 3, seed=0, num_actions=4, **params)
    for i in range(n):
        buf.add(OBS + i, i % 4, 1.0, OBS + i + 1, False)
    return buf


@pytest.mark.parametrize(
    "action, message",
    [
        (3.5, "action must be integers"),
        (np.float32(2), "action must be integers"),
        (True, "action must be integers"),
        ("3", "action must be integers"),
        (-1, "action must be in [0, 4)"),
        (4, "action must be in [0, 4)"),
    ],
)
@pytest.mark.parametrize("name", ["uniform", "per"])
def test_bad_actions_are_refused(name: str, action: object, message: str) -> None:
    buf = _filled(name, n=2)
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        buf.add(OBS, action, 1.0, OBS, False)
    assert len(buf) == 2


def test_negative_action_refused_without_num_actions() -> None:
    buf = samplers.make("uniform", 16, 3)
    with pytest.raises(ValueError, match="action must be >= 0"):
        buf.add(OBS, -2, 1.0, OBS, False)
    group = samplers.make_group("per", 2, 16, 3, seeds=[0, 1], num_actions=4)
    with pytest.raises(ValueError, match=r"action must be in \[0, 4\)"):
        group.add(
            np.array([0, 1]), np.zeros((2, 3)), np.array([1, 9]), np.zeros(2), np.zeros((2, 3)), np.zeros(2, bool)
        )
    assert group.sizes().tolist() == [0, 0]


def test_update_priorities_shapes_and_index_types() -> None:
    buf = _filled()
    batch = buf.sample(4)
    with pytest.raises(ValueError, match="indices must be integers"):
        buf.update_priorities(batch.indices.astype(np.float64) + 0.5, np.ones(4))
    with pytest.raises(ValueError, match="td_errors must be 1-D"):
        buf.update_priorities(batch, np.ones((2, 2)))
    group = samplers.make_group("per", 2, 16, 3, seeds=[0, 1])
    for i in range(4):
        group.add(
            np.array([0, 1]), np.zeros((2, 3)) + i, np.array([0, 1]), np.zeros(2), np.zeros((2, 3)), np.zeros(2, bool)
        )
    gb = group.sample(2)
    with pytest.raises(ValueError, match="indices must be integers"):
        group.update_priorities(gb.indices.astype(np.float32), np.ones((2, 2)))


def test_capacity_beyond_memory_names_the_memory_needed() -> None:
    with pytest.raises(ValueError, match=r"capacity 1000000000000: the replay storage needs [0-9.]+ TiB"):
        samplers.make("per", 10**12, 10)


@pytest.mark.parametrize("name", ["per", "per_dpp"])
def test_a_priority_that_would_overflow_the_sum_tree_is_refused(name: str) -> None:
    buf = _filled(name, alpha=1.0)
    batch = buf.sample(4, td_fn=(lambda c: np.ones(len(c.indices))) if name == "per_dpp" else None)
    tree = buf.group.sampler.tree
    before = tree.total().copy()
    with pytest.raises(ValueError, match="would overflow the sum tree"):
        buf.update_priorities(batch, np.full(4, 1e308))
    assert (tree.total() == before).all()  # nothing was written
    # Sampling still draws distinct slots with positive weights.
    again = buf.sample(8, td_fn=(lambda c: np.ones(len(c.indices))) if name == "per_dpp" else None)
    assert len(set(again.indices.tolist())) > 1 and (again.weights > 0).all()


def test_greedy_map_bandwidth_too_small_is_a_value_error() -> None:
    x = np.random.default_rng(0).normal(size=(8, 3))
    with pytest.raises(ValueError, match="bandwidth"):
        greedy_map(x, 4, bandwidth=1e-300)
    assert len(greedy_map(x, 4, bandwidth=1e-3)) == 4
