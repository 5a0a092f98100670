"""The ``Batch`` a sampler returns: plain numpy arrays, no framework types."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass(slots=True)
class Batch:
    """A sampled minibatch of transitions.

    Shapes are given for a single buffer with batch size ``B``; a batch from a
    :class:`samplers.GroupedReplay` has an extra leading ``[S]`` axis on every
    field (``[S, B, ...]``).

    Attributes:
        indices: int64 [B], storage slots in ``[0, capacity)``.
        weights: float32 [B], importance-sampling weights in ``(0, 1]`` (all 1
            for rules without a correction).
        obs: float32 [B, *obs_shape].
        actions: int64 [B].
        rewards: float32 [B], the reward accumulated over ``steps`` env steps.
        next_obs: float32 [B, *obs_shape], the state ``steps`` env steps later.
        terminated: bool [B].
        steps: int32 [B], number of rewards folded into ``rewards``: the learner
            bootstraps with ``gamma ** steps`` (1 for plain DQN, d+1 for an
            elastic segment).
        generations: int64 [B], write count of each slot when it was sampled;
            ``update_priorities`` ignores a slot whose count has since changed.

    The arrays are freshly allocated for every call to ``sample``; the buffer
    never writes into them afterwards, so a caller may keep or modify them.
    """

    indices: np.ndarray
    weights: np.ndarray
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    steps: np.ndarray
    generations: np.ndarray

    def __len__(self) -> int:
        """Batch size ``B`` (the last axis of ``indices``)."""
        return int(self.indices.shape[-1])

    def group(self, s: int) -> Batch:
        """The batch of group ``s`` of a grouped batch (views, no copy)."""
        # Spelled out: this runs on every single-buffer sample, and the
        # generic fields() loop cost more than the rest of this wrapper.
        return Batch(
            self.indices[s],
            self.weights[s],
            self.obs[s],
            self.actions[s],
            self.rewards[s],
            self.next_obs[s],
            self.terminated[s],
            self.steps[s],
            self.generations[s],
        )

    def take(self, positions: np.ndarray) -> Batch:
        """Rows ``positions`` (along the batch axis of an ungrouped batch), copied."""
        return Batch(*(getattr(self, f.name)[positions] for f in fields(Batch)))
