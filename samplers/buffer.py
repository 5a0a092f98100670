"""``ReplayBuffer``: one buffer, the API users know from cpprb and tianshou.

It is a :class:`~samplers.group.GroupedReplay` with a single group whose
results are returned without the group axis.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from perdpp.samplers.base import check_actions, check_index_array
from perdpp.samplers.batch import Batch
from perdpp.samplers.group import GroupedReplay

_ZERO = np.zeros(1, dtype=np.int64)


class ReplayBuffer:
    """A replay buffer with a pluggable sampling rule. Build with :func:`samplers.make`."""

    def __init__(self, group: GroupedReplay) -> None:
        if group.num_groups != 1:
            raise ValueError("ReplayBuffer wraps a single-group GroupedReplay")
        self.group = group
        self.storage = group.storage
        self.sampler = group.sampler
        self.name = group.name
        self.params = group.params

    @property
    def capacity(self) -> int:
        return self.storage.capacity

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return self.storage.obs_shape

    @property
    def obs_dtype(self) -> np.dtype:
        """How observations are stored: float32, or bool (0/1 bytes); batches are float32 either way."""
        return self.storage.obs_dtype

    def __len__(self) -> int:
        return int(self.storage.size[0])

    def add(
        self, obs: np.ndarray, action: Any, reward: Any, next_obs: np.ndarray, terminated: Any, steps: Any = 1
    ) -> np.ndarray:
        """Add one transition (``obs`` of shape ``obs_shape``) or ``N`` (shape ``[N, *obs_shape]``).

        ``steps`` is the number of env rewards accumulated in ``reward`` (1 for
        one-step DQN, d+1 for an elastic segment). Returns the slots int64 [N].
        """
        obs = self.storage.as_obs(obs)
        next_obs = self.storage.as_obs(next_obs)
        single = obs.ndim == len(self.storage.obs_shape)
        if single:
            n = 1
            obs = obs[None]
            next_obs = next_obs[None]
        else:
            n = obs.shape[0] if obs.ndim else 0
        expect = (n,) + self.storage.obs_shape
        if obs.shape != expect or next_obs.shape != expect:
            raise ValueError(
                f"obs and next_obs must have shape {expect[1:]} or [N, *{expect[1:]}], "
                f"got {obs.shape[single:]} and {next_obs.shape[single:]}"
            )
        action = check_actions(action, self.group.num_actions).reshape(-1)
        reward = np.asarray(reward, dtype=np.float32).reshape(-1)
        terminated = np.asarray(terminated, dtype=np.bool_).reshape(-1)
        steps = np.asarray(steps, dtype=np.int64).reshape(-1)
        if steps.shape[0] == 1 and n != 1:
            steps = np.broadcast_to(steps, (n,))
        for field, arr in (("action", action), ("reward", reward), ("terminated", terminated), ("steps", steps)):
            if arr.shape[0] != n:
                raise ValueError(f"{field} must have {n} entries, got {arr.shape[0]}")
        groups = _ZERO if n == 1 else np.zeros(n, dtype=np.int64)
        slots = self.storage.add(groups, obs, action, reward, next_obs, terminated, steps)
        self.sampler.on_add(groups, slots)
        return slots

    def sample(self, batch_size: int, td_fn: Callable[[Batch], np.ndarray] | None = None) -> Batch:
        """A Batch of ``batch_size`` transitions (fields ``[B, ...]``).

        ``td_fn(candidates) -> |TD| [K]`` is called by ``per_dpp`` with
        refresh="candidates" on the K candidate transitions; others ignore it.
        """
        grouped_fn = None
        if td_fn is not None:

            def grouped_fn(cand: Batch) -> np.ndarray:
                return np.asarray(td_fn(cand.group(0)), dtype=np.float64).reshape(1, -1)

        return self.sampler.sample(batch_size, grouped_fn).group(0)

    def update_priorities(self, batch_or_indices: Batch | np.ndarray, td_errors: np.ndarray) -> int:
        """Set priorities from ``|TD|`` magnitudes ``td_errors`` [B]; returns how many were applied.

        Passing the sampled Batch lets the buffer ignore slots overwritten since
        it was sampled. NaN, inf or negative values raise ValueError.
        """
        if isinstance(batch_or_indices, Batch):
            indices = batch_or_indices.indices.reshape(1, -1)
            generations: np.ndarray | None = np.ascontiguousarray(batch_or_indices.generations, dtype=np.int64).reshape(
                1, -1
            )
        else:
            indices = check_index_array(batch_or_indices).reshape(1, -1)
            generations = None
        indices = np.ascontiguousarray(indices, dtype=np.int64)
        td = np.ascontiguousarray(td_errors, dtype=np.float64)
        if td.ndim != 1:
            raise ValueError(f"td_errors must be 1-D [B] (one per sampled transition), got shape {td.shape}")
        td = td.reshape(1, -1)
        if td.shape != indices.shape:
            raise ValueError(f"td_errors must have {indices.shape[1]} entries, got {td.shape[1]}")
        return self.sampler.update_priorities(indices, generations, td)

    def stats(self) -> dict[str, Any]:
        """The rule's counters of this buffer, e.g. ``samples``, ``beta``, ``dpp_filled``: per-group values
        ``[S]`` become scalars, ``[S, n]`` arrays of ``n``."""
        out: dict[str, Any] = {}
        for key, value in self.sampler.stats().items():
            if isinstance(value, np.ndarray):
                out[key] = value[0].item() if value.ndim == 1 else value[0].copy()
            else:
                out[key] = value
        return out

    def __repr__(self) -> str:
        return f"ReplayBuffer({self.name!r}, capacity={self.capacity}, obs_shape={self.obs_shape}, size={len(self)})"
