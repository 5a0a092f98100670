"""Step mechanisms against returns computed by hand, and the step-mechanism table."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from perdpp import agents
from perdpp.agents.collect import STEP_MECHANISMS, NStep, OneStep, max_stored_steps


def _step(col: NStep | OneStep, t: int, reward: float, *, terminated: bool = False, truncated: bool = False):
    obs = np.full((1, 2), float(t), np.float32)
    feat = torch.zeros(1, 8)
    return col.step(
        np.array([True]),
        obs,
        np.array([t % 8]),
        np.array([reward]),
        obs + 1,
        np.array([terminated]),
        np.array([truncated]),
        feat,
        feat,
    )


def test_nstep_returns_match_a_hand_computed_discounted_sum() -> None:
    col = NStep(1, n=3, gamma=0.5)
    assert _step(col, 0, 1.0) is None and _step(col, 1, 2.0) is None
    rows = _step(col, 2, 4.0)  # the first window is full: 1 + 0.5 * 2 + 0.25 * 4
    assert rows.rewards.tolist() == [3.0] and rows.steps.tolist() == [3] and rows.obs[0, 0] == 0.0
    assert rows.next_obs[0, 0] == 3.0 and not rows.terminated[0]
    rows = _step(col, 3, 8.0)  # 2 + 0.5 * 4 + 0.25 * 8
    assert rows.rewards.tolist() == [6.0] and rows.obs[0, 0] == 1.0
    rows = _step(col, 4, 16.0, terminated=True)  # every pending start flushes, none bootstraps
    assert rows.rewards.tolist() == [4 + 0.5 * 8 + 0.25 * 16, 8 + 0.5 * 16, 16.0]
    assert rows.steps.tolist() == [3, 2, 1] and rows.obs[:, 0].tolist() == [2.0, 3.0, 4.0]
    assert rows.terminated.all() and (rows.next_obs[:, 0] == 5.0).all()
    assert len(col.windows[0]) == 0


def test_nstep_truncation_flushes_bootstrapped() -> None:
    col = NStep(1, n=3, gamma=0.9)
    _step(col, 0, 1.0)
    rows = _step(col, 1, 1.0, truncated=True)
    assert rows.rewards.tolist() == pytest.approx([1.9, 1.0]) and not rows.terminated.any()


def test_step_mechanism_table_covers_every_learner_with_its_longest_transition() -> None:
    assert tuple(STEP_MECHANISMS) == agents.registry.LEARNERS
    assert max_stored_steps(agents.build("dqn")) == 1
    assert max_stored_steps(agents.build("nstep", overrides={"agent.n_step": 5})) == 5
    assert max_stored_steps(agents.build("pded", overrides={"elastic.max_d": 7})) == 7
