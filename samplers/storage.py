"""Preallocated ring storage for transitions, shared by every sampling rule.

Layout (one block per group ``s`` of ``S`` lockstep buffers, ``C`` slots each):

* ``rec``  float32 ``[S, C, W]``: ``obs`` in columns ``[0, D)``, ``next_obs`` in
  ``[D, 2D)``, ``reward`` in column ``2D``; ``W`` is ``2D + 1`` rounded up so a
  row never straddles more cache lines than it must (a power of two up to 16
  floats, else a multiple of 16).
* ``meta`` int64 ``[S, C, 4]``: action, steps, terminated, generation. 32 bytes
  on a 32-byte boundary, so one sample's metadata is one cache line.

Keeping a transition's fields together means a random gather touches two or
three cache lines per sample instead of seven separate arrays.

``generation`` counts how many times a slot has been written; a priority update
that carries the generation seen at sampling time is dropped when they differ.

The sampling rule is not here: rules receive the slots written by each ``add``
and read rows through :func:`gather_rows`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from perdpp.samplers._aligned import aligned_full, format_bytes, memory_limit
from perdpp.samplers.batch import Batch

ACTION, STEPS, TERMINATED, GENERATION = 0, 1, 2, 3
_META_WIDTH = 4

_ADD_ERRORS = {
    1: "group index out of range",
    2: "obs contains NaN or inf",
    3: "next_obs contains NaN or inf",
    4: "reward is NaN or inf",
    5: "steps must be >= 1",
}


def _row_width(d: int) -> int:
    need = 2 * d + 1
    if need <= 16:
        return 1 << (need - 1).bit_length()
    return int(math.ceil(need / 16) * 16)


@njit(cache=True)
def _write_kernel(rec, meta, cursor, size, d, groups, obs, actions, rewards, next_obs, terminated, steps, slots):
    """Write ``N`` transitions into their groups' rings.

    Shapes: ``groups`` int64 [N]; ``obs``/``next_obs`` float32 [N, D]; ``actions``
    int64 [N]; ``rewards`` float32 [N]; ``terminated`` bool [N]; ``steps`` int64
    [N]; ``slots`` int64 [N] (output: slot written for each input row).

    Everything is validated before anything is written, so a rejected call
    leaves the storage untouched. Returns ``(0, -1)`` on success or
    ``(error_code, row)`` for the first bad row. O(N D).
    """
    n = groups.shape[0]
    num_groups = rec.shape[0]
    for k in range(n):
        if groups[k] < 0 or groups[k] >= num_groups:
            return 1, k
        for j in range(d):
            if not np.isfinite(obs[k, j]):
                return 2, k
            if not np.isfinite(next_obs[k, j]):
                return 3, k
        if not np.isfinite(rewards[k]):
            return 4, k
        if steps[k] < 1:
            return 5, k
    capacity = rec.shape[1]
    for k in range(n):
        s = groups[k]
        slot = cursor[s]
        for j in range(d):
            rec[s, slot, j] = obs[k, j]
            rec[s, slot, d + j] = next_obs[k, j]
        rec[s, slot, 2 * d] = rewards[k]
        meta[s, slot, ACTION] = actions[k]
        meta[s, slot, STEPS] = steps[k]
        meta[s, slot, TERMINATED] = 1 if terminated[k] else 0
        meta[s, slot, GENERATION] += 1
        slots[k] = slot
        cursor[s] = slot + 1 if slot + 1 < capacity else 0
        if size[s] < capacity:
            size[s] += 1
    return 0, -1


@njit(cache=True)
def gather_rows(rec, meta, d, indices, out_obs, out_act, out_rew, out_nobs, out_term, out_steps, out_gen):
    """Copy the slots ``indices`` int64 [S, B] (slot of group s) into the outputs.

    Output shapes: ``out_obs``/``out_nobs`` float32 [S, B, D]; the others
    [S, B]; all C-contiguous. Each row is copied through 1-D views with loops
    over their range, which the compiler vectorises (indexing by computed flat
    positions keeps a copy scalar). O(S B D).
    """
    num_groups, b = indices.shape
    for s in range(num_groups):
        for k in range(b):
            slot = indices[s, k]
            row = rec[s, slot]
            src, dst = row[:d], out_obs[s, k]
            for j in range(d):
                dst[j] = src[j]
            src, dst = row[d : 2 * d], out_nobs[s, k]
            for j in range(d):
                dst[j] = src[j]
            out_rew[s, k] = row[2 * d]
            m = meta[s, slot]
            out_act[s, k] = m[ACTION]
            out_steps[s, k] = m[STEPS]
            out_term[s, k] = m[TERMINATED] != 0
            out_gen[s, k] = m[GENERATION]


@njit(cache=True)
def touch_rows(rec, meta, indices):
    """Load one value from every cache line of the rows ``indices`` [S, B]; returns their sum.

    Nothing depends on these loads, so the out-of-order core issues the misses
    of many rows at once; the copy that follows then hits cache. Without it a
    random gather of 256 rows was ~3x slower (each row's copy is long enough
    that only two or three rows' misses fit in the reorder window).
    ``indices`` int64 [S, B]; O(S B W / 16) loads, no stores.
    """
    num_groups, b = indices.shape
    w = rec.shape[2]
    touch = 0.0
    for s in range(num_groups):
        for k in range(b):
            i = indices[s, k]
            for c in range(0, w, 16):
                touch += rec[s, i, c]
            touch += meta[s, i, 0]
    return touch


@njit(cache=True)
def _gather_kernel(rec, meta, d, indices, out_obs, out_act, out_rew, out_nobs, out_term, out_steps, out_gen):
    """Gather rows ``indices`` int64 [S, B] (slots of each group). O(S B D).

    Returns the touch-pass sum (so the compiler keeps those loads).
    """
    touch = touch_rows(rec, meta, indices)
    gather_rows(rec, meta, d, indices, out_obs, out_act, out_rew, out_nobs, out_term, out_steps, out_gen)
    return touch


def storage_bytes(num_groups: int, capacity: int, obs_dim: int) -> int:
    """Bytes a :class:`RingStorage` of that size allocates: ``S * C * (4 W + 32)``."""
    return int(num_groups) * int(capacity) * (4 * _row_width(int(obs_dim)) + 8 * _META_WIDTH)


class RingStorage:
    """``S`` preallocated ring buffers of ``capacity`` transitions each.

    Memory: ``S * capacity * (4 W + 32)`` bytes, allocated once. ``add`` is
    O(N D); the oldest slot of a full ring is overwritten first.
    """

    def __init__(self, num_groups: int, capacity: int, obs_shape: tuple[int, ...]) -> None:
        if num_groups < 1:
            raise ValueError(f"num_groups must be >= 1, got {num_groups}")
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.num_groups = int(num_groups)
        self.capacity = int(capacity)
        self.obs_shape = tuple(int(x) for x in obs_shape)
        self.obs_dim = int(np.prod(self.obs_shape, dtype=np.int64))
        if self.obs_dim < 1:
            raise ValueError(f"obs_shape must have at least one element, got {obs_shape}")
        self.row_width = _row_width(self.obs_dim)
        need = storage_bytes(self.num_groups, self.capacity, self.obs_dim)
        limit = memory_limit()
        if need > limit:
            raise ValueError(
                f"capacity {self.capacity}: the replay storage needs {format_bytes(need)} "
                f"({self.num_groups} group(s) x {self.capacity} slots x "
                f"{need // (self.num_groups * self.capacity)} bytes), more than the "
                f"{format_bytes(limit)} of memory here"
            )
        try:
            self.rec = aligned_full((self.num_groups, self.capacity, self.row_width), 0.0, np.float32)
            self.meta = aligned_full((self.num_groups, self.capacity, _META_WIDTH), 0, np.int64)
        except MemoryError:
            raise ValueError(
                f"capacity {self.capacity}: cannot allocate the replay storage's {format_bytes(need)}"
            ) from None
        self.cursor = np.zeros(self.num_groups, dtype=np.int64)
        self.size = np.zeros(self.num_groups, dtype=np.int64)

    def add(
        self,
        groups: np.ndarray,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        steps: np.ndarray,
    ) -> np.ndarray:
        """Write ``N`` transitions; returns the int64 [N] slots written (per group)."""
        n = groups.shape[0]
        d = self.obs_dim
        obs2 = np.ascontiguousarray(obs, dtype=np.float32).reshape(n, d)
        nobs2 = np.ascontiguousarray(next_obs, dtype=np.float32).reshape(n, d)
        slots = np.empty(n, dtype=np.int64)
        code, row = _write_kernel(
            self.rec,
            self.meta,
            self.cursor,
            self.size,
            d,
            np.ascontiguousarray(groups, dtype=np.int64),
            obs2,
            np.ascontiguousarray(actions, dtype=np.int64).reshape(n),
            np.ascontiguousarray(rewards, dtype=np.float32).reshape(n),
            nobs2,
            np.ascontiguousarray(terminated, dtype=np.bool_).reshape(n),
            np.ascontiguousarray(steps, dtype=np.int64).reshape(n),
            slots,
        )
        if code:
            raise ValueError(f"add: {_ADD_ERRORS[code]} (row {row})")
        return slots

    def empty_batch(self, num_groups: int, batch_size: int) -> Batch:
        """Fresh, uninitialised output arrays of a grouped batch ``[num_groups, batch_size]`` (weights too)."""
        shape = (num_groups, batch_size)
        return Batch(
            indices=np.empty(shape, np.int64),
            weights=np.empty(shape, np.float32),
            obs=np.empty(shape + (self.obs_dim,), np.float32),
            actions=np.empty(shape, np.int64),
            rewards=np.empty(shape, np.float32),
            next_obs=np.empty(shape + (self.obs_dim,), np.float32),
            terminated=np.empty(shape, np.bool_),
            steps=np.empty(shape, np.int32),
            generations=np.empty(shape, np.int64),
        )

    def shape_obs(self, out: Batch) -> Batch:
        """Reshape the flat ``[S, B, D]`` observation fields to ``[S, B, *obs_shape]`` in place."""
        if self.obs_shape != (self.obs_dim,):
            lead = out.obs.shape[:-1]
            out.obs = out.obs.reshape(lead + self.obs_shape)
            out.next_obs = out.next_obs.reshape(lead + self.obs_shape)
        return out

    def gather(self, indices: np.ndarray) -> Batch:
        """Rows of ``indices`` int64 [S, B] as a grouped Batch with weights 1."""
        indices = np.ascontiguousarray(indices, dtype=np.int64)
        out = self.empty_batch(indices.shape[0], indices.shape[1])
        out.indices[...] = indices
        out.weights[...] = 1.0
        _gather_kernel(
            self.rec,
            self.meta,
            self.obs_dim,
            indices,
            out.obs,
            out.actions,
            out.rewards,
            out.next_obs,
            out.terminated,
            out.steps,
            out.generations,
        )
        return self.shape_obs(out)

    def generations_of(self, indices: np.ndarray) -> np.ndarray:
        """Current generation of slots ``indices`` [S, B] (int64 [S, B])."""
        s = np.arange(indices.shape[0])[:, None]
        return self.meta[s, indices, GENERATION]
