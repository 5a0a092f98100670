"""``agents.train(..., on_epoch=...)``: the per-epoch hook that tuning prunes with."""

from __future__ import annotations

import numpy as np
import pytest

from perdpp import agents

TINY = {
    "train.epochs": 3,
    "train.epoch_steps": 100,
    "agent.learning_starts": 50,
    "env.max_episode_steps": 50,
    "train.final_window": 1,
}


def test_on_epoch_sees_each_epochs_success_rates() -> None:
    calls: list[tuple[int, np.ndarray]] = []
    results = agents.train(agents.build("dqn", overrides=TINY), [0, 1], on_epoch=lambda e, r: calls.append((e, r)))
    assert [e for e, _ in calls] == [0, 1, 2]
    for e, rates in calls:
        assert rates.shape == (2,)
        assert list(rates) == [results[s].curve[e]["success_rate"] for s in range(2)]


def test_an_exception_from_on_epoch_stops_training() -> None:
    class Stop(Exception):
        pass

    seen: list[int] = []

    def hook(epoch: int, rates: np.ndarray) -> None:
        seen.append(epoch)
        if epoch == 1:
            raise Stop

    with pytest.raises(Stop):
        agents.train(agents.build("dqn", overrides=TINY), [0], on_epoch=hook)
    assert seen == [0, 1]
