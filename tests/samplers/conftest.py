"""Shared fixtures for the sampler tests."""

from __future__ import annotations

import numpy as np
import pytest

OBS_SHAPE = (3,)


def fill_buffer(buf, n: int, rng: np.random.Generator, obs_shape=OBS_SHAPE, num_actions: int = 8):
    """Add ``n`` random transitions to a ReplayBuffer."""
    obs = rng.normal(size=(n,) + tuple(obs_shape)).astype(np.float32)
    nobs = rng.normal(size=(n,) + tuple(obs_shape)).astype(np.float32)
    return buf.add(
        obs, rng.integers(0, num_actions, n), rng.normal(size=n), nobs, rng.random(n) < 0.1, steps=rng.integers(1, 4, n)
    )


@pytest.fixture
def filler():
    return fill_buffer


def abs_reward_td(cand):
    """A deterministic stand-in for a learner's |TD| on candidates (any leading axes)."""
    return np.abs(cand.rewards).astype(np.float64) + 0.01


@pytest.fixture
def td_fn():
    return abs_reward_td
