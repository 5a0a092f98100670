"""``GroupedReplay``: S independent replay buffers served by one call per step.

The agents train S seeds in lockstep; paying S Python calls per environment
step for add, sample and update would dominate the step time. Here one call
covers all S buffers: they share one storage array and one tree array with a
leading ``[S]`` axis, and the kernels loop over groups. Buffer ``s`` still
draws only from its own generator (``default_rng(seeds[s])``), so its
behaviour is bit-for-bit that of a lone buffer with the same seed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from perdpp.samplers.base import Sampler, check_actions, check_index_array
from perdpp.samplers.batch import Batch
from perdpp.samplers.storage import RingStorage


class GroupedReplay:
    """S lockstep buffers of one sampling rule. Build with :func:`samplers.make_group`."""

    def __init__(
        self,
        sampler_cls: type[Sampler],
        num_groups: int,
        capacity: int,
        obs_shape: tuple[int, ...],
        seeds: list[int],
        params: Any,
        num_actions: int | None = None,
        obs_dtype: Any = np.float32,
    ) -> None:
        self.storage = RingStorage(num_groups, capacity, obs_shape, obs_dtype)
        self.num_actions = num_actions  # None: only negative actions are refused
        self.seeds = list(seeds)
        self.rngs = [np.random.default_rng(s) for s in self.seeds]
        self.sampler = sampler_cls(self.storage, self.rngs, params)
        # A rule with the base update_priorities validates and ignores them.
        self._keeps_no_priorities = sampler_cls.update_priorities is Sampler.update_priorities
        self.name = sampler_cls.name
        self.params = params

    @property
    def capacity(self) -> int:
        """Slots per buffer."""
        return self.storage.capacity

    @property
    def num_groups(self) -> int:
        """S, the number of buffers."""
        return self.storage.num_groups

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return self.storage.obs_shape

    @property
    def obs_dtype(self) -> np.dtype:
        """How observations are stored: float32, or bool (0/1 bytes); batches are float32 either way."""
        return self.storage.obs_dtype

    def sizes(self) -> np.ndarray:
        """int64 [S]: transitions held by each buffer."""
        return self.storage.size.copy()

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
        """Add ``N`` transitions, row ``n`` to buffer ``groups[n]``; returns their slots int64 [N].

        ``obs``/``next_obs`` [N, *obs_shape]; ``action``, ``reward``,
        ``terminated``, ``steps`` [N] (``steps`` may be a scalar). Rows of one
        group are written in order. NaN/inf observations or rewards,
        ``steps < 1`` and, with obs_dtype bool, observations with an element
        other than 0 or 1 are rejected (ValueError) before anything is written.
        """
        groups = np.asarray(groups, dtype=np.int64)
        if groups.ndim == 0:
            groups = groups.reshape(1)
        n = groups.shape[0]
        obs = self.storage.as_obs(obs)
        next_obs = self.storage.as_obs(next_obs)
        expect = (n,) + self.storage.obs_shape
        if obs.shape != expect or next_obs.shape != expect:
            raise ValueError(f"obs and next_obs must have shape {expect}, got {obs.shape} and {next_obs.shape}")
        steps = np.asarray(steps, dtype=np.int64)
        if steps.ndim == 0:
            steps = np.full(n, steps, np.int64)
        for field, arr in (("action", action), ("reward", reward), ("terminated", terminated), ("steps", steps)):
            shape = arr.shape if isinstance(arr, np.ndarray) else np.shape(arr)
            if shape != (n,):
                raise ValueError(f"{field} must have shape ({n},), got {shape}")
        action = check_actions(action, self.num_actions)
        slots = self.storage.add(groups, obs, action, reward, next_obs, terminated, steps)
        self.sampler.on_add(groups, slots)
        return slots

    def sample(self, batch_size: int, td_fn: Callable[[Batch], np.ndarray] | None = None) -> Batch:
        """A Batch with fields ``[S, batch_size, ...]``, one row of draws per buffer.

        ``td_fn(candidates)`` (per_dpp with refresh="candidates") receives a
        grouped candidate Batch ``[S, K, ...]`` and must return ``|TD|`` [S, K].
        """
        return self.sampler.sample(batch_size, td_fn)

    @property
    def candidate_rows(self) -> np.ndarray | None:
        """int64 [S, B]: the last sample's rows as positions in the candidate batch its ``td_fn`` got, or None."""
        return self.sampler.candidate_rows

    def update_priorities(self, batch_or_indices: Batch | np.ndarray, td_errors: np.ndarray) -> int:
        """Set priorities from ``|TD|`` magnitudes ``td_errors`` [S, B]; returns how many applied.

        With a Batch, slots written since it was sampled are ignored. NaN,
        inf or negative values raise ValueError.
        """
        if isinstance(batch_or_indices, Batch):
            indices = batch_or_indices.indices
            generations: np.ndarray | None = batch_or_indices.generations
        else:
            indices = check_index_array(batch_or_indices)
            generations = None
        indices = np.ascontiguousarray(indices, dtype=np.int64)
        # A rule that keeps no priorities only validates them: no float64 copy for it.
        td = np.asarray(td_errors) if self._keeps_no_priorities else np.ascontiguousarray(td_errors, dtype=np.float64)
        if indices.ndim != 2 or indices.shape[0] != self.num_groups or td.shape != indices.shape:
            raise ValueError(
                f"indices and td_errors must both have shape [S={self.num_groups}, B]; "
                f"got {indices.shape} and {td.shape}"
            )
        if generations is not None:
            generations = np.ascontiguousarray(generations, dtype=np.int64)
        return self.sampler.update_priorities(indices, generations, td)

    def stats(self) -> dict[str, Any]:
        """The rule's counters; per-group values are arrays [S]."""
        return self.sampler.stats()

    def __repr__(self) -> str:
        return (
            f"GroupedReplay({self.name!r}, num_groups={self.num_groups}, capacity={self.capacity}, "
            f"obs_shape={self.obs_shape}, sizes={self.storage.size.tolist()})"
        )
