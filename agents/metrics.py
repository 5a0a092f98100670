"""The paper's metrics: per-epoch success rate, final convergence success, convergence epoch."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def final_success(success_rates: Sequence[float], window: int = 10) -> float:
    """Final convergence success rate: mean success rate of the last ``window`` epochs (the paper's)."""
    if not success_rates:
        raise ValueError("no epochs")
    tail = list(success_rates)[-window:]
    return float(np.mean(tail))


def convergence_epoch(success_rates: Sequence[float], final: float) -> int:
    """First epoch (1-based, as the paper counts) whose success rate reaches ``final``.

    A tolerance of 1e-9 absorbs float round-off of the mean; always defined because the
    maximum of the last window is >= its mean.
    """
    for i, r in enumerate(success_rates):
        if r >= final - 1e-9:
            return i + 1
    return len(success_rates)


def length_histogram(steps: np.ndarray, groups: np.ndarray, num_groups: int, max_len: int) -> np.ndarray:
    """Counts ``[num_groups, max_len]`` of stored-transition lengths: column i counts ``steps == i + 1``."""
    hist = np.zeros((num_groups, max_len), np.int64)
    np.add.at(hist, (groups, np.minimum(steps, max_len) - 1), 1)
    return hist
