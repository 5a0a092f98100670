"""Epsilon-greedy exploration for every agent of every seed: per-seed generators, draws made ahead in blocks."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from perdpp.agents.collect import N_ACTIONS
from perdpp.agents.seeds import STREAM_EXPLORE, stream_rng


@njit(cache=True)
def _choose_kernel(coins, random_actions, j, eps, greedy, out):  # pragma: no cover - numba
    """``out[s, a] = random_actions[s, j, a] if coins[s, j, a] < eps else greedy[s, a]``. O(S k)."""
    for s in range(out.shape[0]):
        for a in range(out.shape[1]):
            out[s, a] = random_actions[s, j, a] if coins[s, j, a] < eps else greedy[s, a]


class Exploration:
    """Linear epsilon decay over env steps; each seed's draws come from that seed's own stream.

    Seed s draws, per block of ``block`` env steps, ``[block, k]`` coins and then
    ``[block, k]`` random actions in ``0 .. n_actions - 1``, so its actions depend on s alone (not on the other
    seeds of the group). The block size is part of each random stream: it comes from
    the task kind (``agents.tasks``), and changing it changes every run.
    """

    def __init__(
        self,
        seeds: Sequence[int],
        k: int,
        block: int,
        eps_start: float,
        eps_end: float,
        decay_steps: int,
        n_actions: int = N_ACTIONS,
        decay_start: int = 0,
    ) -> None:
        self.rngs = [stream_rng(s, STREAM_EXPLORE) for s in seeds]
        self.k, self.block, self.n_actions = int(k), int(block), int(n_actions)
        self.eps_start, self.eps_end, self.decay, self.decay_start = eps_start, eps_end, decay_steps, decay_start
        self.coins = np.empty((len(self.rngs), self.block, self.k))
        self.random_actions = np.empty((len(self.rngs), self.block, self.k), np.int64)

    def epsilon(self, step: int) -> float:
        """Epsilon at env step ``step`` (0-based): ``eps_start`` until ``decay_start``, then linear to ``eps_end``
        over ``decay_steps``."""
        frac = min(1.0, (step - self.decay_start) / self.decay) if step > self.decay_start else 0.0
        return self.eps_start + frac * (self.eps_end - self.eps_start)

    def choose(self, step: int, greedy: np.ndarray) -> np.ndarray:
        """Actions ``[S, k]``: each agent's random action with probability epsilon, else ``greedy [S, k]``."""
        j = step % self.block
        if j == 0:
            for s, rng in enumerate(self.rngs):
                self.coins[s] = rng.random((self.block, self.k))
                self.random_actions[s] = rng.integers(0, self.n_actions, (self.block, self.k))
        out = np.empty((len(self.rngs), self.k), np.int64)
        _choose_kernel(
            self.coins,
            self.random_actions,
            j,
            self.epsilon(step),
            np.ascontiguousarray(greedy, dtype=np.int64).reshape(out.shape),
            out,
        )
        return out
