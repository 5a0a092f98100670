"""The paper's metrics: per-epoch success rate, final convergence success, convergence epoch."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit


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


@njit(cache=True)
def _count_lengths(flat, groups, steps, max_len):  # pragma: no cover - numba
    """``flat[groups[i] * max_len + steps[i] - 1] += 1`` for every row ``i``, repeats counted (as ``np.add.at``);
    returns the first row outside ``flat`` (nothing counted then), else -1."""
    n = flat.shape[0]
    for i in range(groups.shape[0]):
        j = groups[i] * max_len + steps[i] - 1
        if steps[i] < 1 or steps[i] > max_len or j < 0 or j >= n:
            return i
    for i in range(groups.shape[0]):
        flat[groups[i] * max_len + steps[i] - 1] += 1
    return -1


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
        # This epoch's per-update losses [S] and |TD| [S, B], summed at its end (``_update_sums``).
        self._losses: list[np.ndarray] = []
        self._tds: list[np.ndarray] = []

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
        bad = _count_lengths(self._flat, groups, steps, self.max_len)
        if bad >= 0:
            raise ValueError(
                f"stored row {bad}: group {groups[bad]} / length {steps[bad]} outside "
                f"{len(self.count)} seeds x lengths 1..{self.max_len}"
            )

    def loss(self, loss: np.ndarray, td_abs: np.ndarray) -> None:
        """Add one update's per-seed loss ``[S]`` and its TD errors ``|TD|`` ``[S, B]`` (kept, not copied:
        the caller must not write to them afterwards)."""
        self._losses.append(loss)
        self._tds.append(td_abs)

    def _update_sums(self) -> tuple[np.ndarray, np.ndarray, int]:
        """Per seed, the float64 sums over this epoch's updates of the loss and of the mean ``|TD|``, and the count.

        The sums run in update order (``cumsum``) over each update's float32 ``td_abs.mean(axis=1)``,
        as a running ``+=`` after every update would.
        """
        n = len(self._losses)
        if n == 0:
            return np.zeros(len(self.count)), np.zeros(len(self.count)), 0
        losses = np.stack(self._losses).astype(np.float64)
        tds = np.stack(self._tds).mean(axis=2).astype(np.float64)
        return np.cumsum(losses, axis=0)[-1], np.cumsum(tds, axis=0)[-1], n

    def close(self) -> list[dict[str, object]]:
        """This epoch's rows (one per seed, without greedy/timing fields); resets the accumulators."""
        lengths = np.arange(1, self.max_len + 1)
        loss_sum, td_sum, loss_n = self._update_sums()
        rows = []
        for i in range(len(self.count)):
            n, stored = int(self.count[i]), int(self.hist[i].sum())
            rows.append(
                {
                    "episodes": n,
                    "success_rate": float(self.success[i] / n) if n else 0.0,
                    "mean_return": float(self.return_sum[i] / n) if n else 0.0,
                    "mean_steps": float((self.hist[i] * lengths).sum() / stored) if stored else 0.0,
                    "steps_hist": [int(x) for x in self.hist[i]],
                    "stored": stored,
                    "cap_share": float(self.hist[i, -1] / stored) if stored else None,
                    "loss": float(loss_sum[i] / loss_n) if loss_n else 0.0,
                    "td_mean_abs": float(td_sum[i] / loss_n) if loss_n else None,
                }
            )
        self.total_hist += self.hist
        self.hist[:] = 0
        self.count[:] = 0
        self.success[:] = 0
        self.return_sum[:] = 0.0
        self._losses.clear()
        self._tds.clear()
        return rows
