"""Per-epoch value diagnostics: how large the Q-values are and how far the target net lags.

The training loop hands the probe every env step's observations (the states the agents
act from) and the mask of agents that act; at the epoch's end the probe evaluates the
online and the target network, as they are then, on the states visited in the epoch
(one batched forward of each net, so the cost is one forward pass per epoch, not per
step) and gives per seed:

- ``q_mean_abs``: mean of ``|Q_online(s, a)|`` over the visited states and all actions;
- ``q_max_abs``: the largest ``|Q_online(s, a)|`` among them;
- ``target_gap``: mean of ``|Q_online(s, a) - Q_target(s, a)|`` over the same pairs.

Values are in stored-reward units (paper rewards times ``agent.reward_scale``), the units
the TD errors and the loss are in. A growing ``q_max_abs`` beyond what the reward can pay
(the goal's value plus a path of "closer" rewards) is the mark of a value that feeds on
itself, such as a loop of rewarded moves bootstrapped through truncation.
"""

from __future__ import annotations

import numpy as np

from perdpp.agents.learner import Learner

KEYS = ("q_mean_abs", "q_max_abs", "target_gap")


class ValueProbe:
    """Collects one epoch's visited states ``[T, S, k, D]`` and measures the nets on them."""

    def __init__(self, num_seeds: int, k: int, obs_dim: int, epoch_steps: int) -> None:
        self.obs = np.zeros((epoch_steps, num_seeds, k, obs_dim), np.float32)
        self.acting = np.zeros((epoch_steps, num_seeds, k), bool)
        self.n = 0

    def visit(self, obs: np.ndarray, acting: np.ndarray) -> None:
        """This env step's observations ``[S, k, D]`` and acting mask ``[S, k]``."""
        self.obs[self.n] = obs
        self.acting[self.n] = acting
        self.n += 1

    def close(self, learner: Learner) -> list[dict[str, float | None]]:
        """The epoch's per-seed measures (see the module docstring); resets the probe."""
        n, s = self.n, self.obs.shape[1]
        self.n = 0
        if n == 0:
            return [dict.fromkeys(KEYS) for _ in range(s)]
        x = np.ascontiguousarray(self.obs[:n].transpose(1, 0, 2, 3).reshape(s, -1, self.obs.shape[3]))
        mask = np.ascontiguousarray(self.acting[:n].transpose(1, 0, 2).reshape(s, -1))
        q = learner.q_values(x)[0]
        qt = learner.target_q_values(x)
        out = []
        for i in range(s):
            m = mask[i]
            if not m.any():
                out.append(dict.fromkeys(KEYS))
                continue
            qi, ti = q[i][m], qt[i][m]
            a = np.abs(qi)
            out.append(
                {
                    "q_mean_abs": float(a.mean()),
                    "q_max_abs": float(a.max()),
                    "target_gap": float(np.abs(qi - ti).mean()),
                }
            )
        return out
