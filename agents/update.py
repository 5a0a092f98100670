"""One gradient step of a lockstep group, shared by every task kind and step mechanism.

Sample a batch per seed from the grouped buffer (handing the sampler the learner's TD
errors of its candidates, which a rule uses when it refreshes priorities before
choosing, as per_dpp does for Table 3.1 step 8), update the networks, and give the
fresh TD errors back to the sampler as priorities. The wall time is split into the
learner's part (the update and the candidates' TD errors) and the sampler's
(everything else in ``sample`` and ``update_priorities``). Each sampled batch is also
shown to the sampler diagnostics (``agents.sampler_diagnostics``), read only and
outside both timings; ``close_epoch`` returns their per-seed epoch values.
"""

from __future__ import annotations

import time
from typing import Protocol

import numpy as np

from perdpp.agents.learner import Learner
from perdpp.agents.sampler_diagnostics import SamplerDiagnostics
from perdpp.samplers.base import GroupTdFn, Sampler
from perdpp.samplers.batch import Batch
from perdpp.samplers.storage import RingStorage


class GroupedBuffer(Protocol):
    """The grouped replay the loop trains from (``samplers.GroupedReplay``): S buffers in lockstep."""

    storage: RingStorage  # read by the sampler diagnostics
    num_actions: int | None
    sampler: Sampler  # its weight exponent and counters, read by the sampler diagnostics

    def sizes(self) -> np.ndarray:
        """int64 ``[S]``: transitions held by each buffer."""
        ...

    def add(
        self,
        groups: np.ndarray,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        steps: np.ndarray | int = 1,
    ) -> np.ndarray:
        """Add rows, row n to buffer ``groups[n]``; returns their slots."""
        ...

    def sample(self, batch_size: int, td_fn: GroupTdFn | None = None) -> Batch:
        """A grouped Batch ``[S, batch_size, ...]``; ``td_fn(candidates) -> |TD| [S, K]`` for rules that refresh."""
        ...

    def update_priorities(self, batch_or_indices: Batch | np.ndarray, td_errors: np.ndarray) -> int:
        """New priorities from ``|TD|`` ``[S, B]``; returns how many were applied."""
        ...


class Updater:
    """``step()`` runs one update of every seed of ``learner`` from ``buffer``.

    ``cells``: the observations are maze observations, so the diagnostics count start cells
    (``agents.sampler_diagnostics``); without, ``start_cells`` is None.
    """

    def __init__(self, learner: Learner, buffer: GroupedBuffer, batch_size: int, *, cells: bool = True) -> None:
        self.learner = learner
        self.buffer = buffer
        self.batch_size = batch_size
        self._td_s = 0.0
        self.diagnostics = SamplerDiagnostics(buffer.storage, buffer.num_actions, cells=cells)

    def _td_fn(self, candidates: Batch) -> np.ndarray:
        t = time.perf_counter()
        out = self.learner.td_errors(candidates)
        self._td_s += time.perf_counter() - t
        return out

    def step(self) -> tuple[float, float]:
        """One update; returns ``(learner seconds, sampler seconds)``. The loss is ``learner.last_loss``."""
        self._td_s = 0.0
        ta = time.perf_counter()
        batch = self.buffer.sample(self.batch_size, td_fn=self._td_fn)
        tb = time.perf_counter()
        td = self.learner.update(batch, self.buffer.candidate_rows)
        tc = time.perf_counter()
        self.buffer.update_priorities(batch, td)
        td_end = time.perf_counter()
        self.diagnostics.observe(batch, self.buffer.sampler.weight_exponent())
        return (tc - tb) + self._td_s, (tb - ta) - self._td_s + (td_end - tc)

    def close_epoch(self) -> list[dict[str, float | None]]:
        """Per seed, the sampler diagnostics of the updates since the last call (all None if there were none)."""
        return self.diagnostics.close_epoch(self.buffer.sampler.stats())
