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


class EpochLog:
    """Per-seed accumulators of the running epoch, turned into one curve row per seed at its end.

    An episode belongs to the epoch in which it ends; success rate = successful / completed
    episodes (exploration included); returns in paper reward units.
    """

    def __init__(self, num_seeds: int, max_len: int) -> None:
        self.max_len = max_len
        self.ep_return = np.zeros(num_seeds)  # running return of each seed's current episode
        self.count = np.zeros(num_seeds, np.int64)
        self.success = np.zeros(num_seeds, np.int64)
        self.return_sum = np.zeros(num_seeds)
        self.hist = np.zeros((num_seeds, max_len), np.int64)  # stored transitions by length, this epoch
        self._flat = self.hist.reshape(-1)  # a view
        self.total_hist = np.zeros((num_seeds, max_len), np.int64)
        self.loss_sum = np.zeros(num_seeds)
        self.td_sum = np.zeros(num_seeds)
        self.loss_n = 0

    def step(self, reward: np.ndarray, done: np.ndarray, success: np.ndarray | None) -> None:
        """Rewards ``[S]`` of this env step (summed over a seed's agents); ``done``/``success`` ``[S]``
        for episodes that ended (None: none did)."""
        self.ep_return += reward
        if success is not None:
            self.count += done
            self.success += success & done
            self.return_sum += np.where(done, self.ep_return, 0.0)
            self.ep_return[done] = 0.0

    def stored(self, groups: np.ndarray, steps: np.ndarray) -> None:
        """Count stored transitions ``groups[i]`` of length ``steps[i]``."""
        # k agents of one seed may store rows of equal length in one env step: unbuffered add.
        np.add.at(self._flat, groups * self.max_len + (steps - 1), 1)

    def loss(self, loss: np.ndarray, td_abs: np.ndarray) -> None:
        """Add one update's per-seed loss ``[S]`` and its TD errors ``|TD|`` ``[S, B]``."""
        self.loss_sum += loss
        self.td_sum += td_abs.mean(axis=1)
        self.loss_n += 1

    def close(self) -> list[dict[str, object]]:
        """This epoch's rows (one per seed, without greedy/timing fields); resets the accumulators."""
        lengths = np.arange(1, self.max_len + 1)
        rows = []
        for i in range(len(self.count)):
            n, stored = int(self.count[i]), int(self.hist[i].sum())
            rows.append({
                "episodes": n,
                "success_rate": float(self.success[i] / n) if n else 0.0,
                "mean_return": float(self.return_sum[i] / n) if n else 0.0,
                "mean_steps": float((self.hist[i] * lengths).sum() / stored) if stored else 0.0,
                "steps_hist": [int(x) for x in self.hist[i]],
                "stored": stored,
                "cap_share": float(self.hist[i, -1] / stored) if stored else None,
                "loss": float(self.loss_sum[i] / self.loss_n) if self.loss_n else 0.0,
                "td_mean_abs": float(self.td_sum[i] / self.loss_n) if self.loss_n else None,
            })
        self.total_hist += self.hist
        self.hist[:] = 0
        self.count[:] = 0
        self.success[:] = 0
        self.return_sum[:] = 0.0
        self.loss_sum[:] = 0.0
        self.td_sum[:] = 0.0
        self.loss_n = 0
        return rows
