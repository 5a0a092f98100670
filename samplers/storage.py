"""Preallocated ring storage for transitions, shared by every sampling rule.

Layout (one block per group ``s`` of ``S`` lockstep buffers, ``C`` slots each), set by
``obs_dtype``:

* float32 (the default): ``rec`` float32 ``[S, C, W]``: ``obs`` in columns ``[0, D)``,
  ``next_obs`` in ``[D, 2D)``, ``reward`` in column ``2D``; ``W`` is ``2D + 1`` rounded up
  so a row never straddles more cache lines than it must (a power of two up to 16 floats,
  else a multiple of 16). ``obs_rec`` is ``rec`` itself and ``reward_col`` is ``2D``.
* bool, for observations whose every element is 0 or 1 (MinAtar's images): ``obs_rec``
  uint8 ``[S, C, W]`` holds ``obs`` in ``[0, D)`` and ``next_obs`` in ``[D, 2D)`` as 0/1
  bytes, ``W`` being ``2D`` rounded up the same way in bytes (a power of two up to 64, else
  a multiple of 64); ``rec`` float32 ``[S, C, 1]`` holds the reward (``reward_col`` 0).
* ``meta`` int64 ``[S, C, 4]`` in both: action, steps, terminated, generation. 32 bytes
  on a 32-byte boundary, so one sample's metadata is one cache line.

Readers take ``(obs_rec, rec, reward_col, meta)`` and return float32 observations: a 0/1
observation reads back the same from either layout, bit for bit (a ``-0.0`` is stored
as 0 in the bool one). Keeping a transition's fields together means a random gather
touches a few cache lines per sample instead of seven separate arrays.

``generation`` counts how many times a slot has been written; a priority update
that carries the generation seen at sampling time is dropped when they differ.

The sampling rule is not here: rules receive the slots written by each ``add``
and read rows through :func:`gather_rows`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from perdpp.samplers._aligned import CACHE_LINE, aligned_full, format_bytes, memory_limit
from perdpp.samplers.batch import Batch

ACTION, STEPS, TERMINATED, GENERATION = 0, 1, 2, 3
_META_WIDTH = 4

#: The observation dtypes a storage keeps (``obs_dtype``).
OBS_DTYPES = (np.dtype(np.float32), np.dtype(np.bool_))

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


def _byte_row_width(d: int) -> int:
    """Bytes of a bool layout's observation row: ``2D`` rounded as :func:`_row_width` rounds floats."""
    need = 2 * d
    if need <= CACHE_LINE:
        return 1 << (need - 1).bit_length()
    return int(math.ceil(need / CACHE_LINE) * CACHE_LINE)


def check_obs_dtype(obs_dtype: Any) -> np.dtype:
    """``obs_dtype`` as a numpy dtype if it is float32 or bool; one-line ValueError otherwise."""
    try:
        dt = None if obs_dtype is None else np.dtype(obs_dtype)
    except (TypeError, ValueError):
        dt = None
    if dt not in OBS_DTYPES:
        raise ValueError(f"obs_dtype must be float32 or bool (np.float32 or np.bool_), got {obs_dtype!r}")
    return dt


@njit(cache=True)
def _place(meta, cursor, size, s, action, steps, terminated):
    """Write the metadata of one transition into group ``s``'s next slot, advance its ring; returns the slot."""
    capacity = meta.shape[1]
    slot = cursor[s]
    meta[s, slot, ACTION] = action
    meta[s, slot, STEPS] = steps
    meta[s, slot, TERMINATED] = 1 if terminated else 0
    meta[s, slot, GENERATION] += 1
    cursor[s] = slot + 1 if slot + 1 < capacity else 0
    if size[s] < capacity:
        size[s] += 1
    return slot


@njit(cache=True)
def _write_kernel(rec, meta, cursor, size, d, groups, obs, actions, rewards, next_obs, terminated, steps, slots):
    """Write ``N`` transitions into their groups' rings (float32 layout).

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
    for k in range(n):
        s = groups[k]
        slot = cursor[s]
        for j in range(d):
            rec[s, slot, j] = obs[k, j]
            rec[s, slot, d + j] = next_obs[k, j]
        rec[s, slot, 2 * d] = rewards[k]
        slots[k] = _place(meta, cursor, size, s, actions[k], steps[k], terminated[k])
    return 0, -1


@njit(cache=True)
def _write_bits_kernel(
    obs_rec, rec, meta, cursor, size, d, groups, obs, actions, rewards, next_obs, terminated, steps, slots
):
    """:func:`_write_kernel` for the bool layout: ``obs``/``next_obs`` uint8 [N, D] codes from
    :func:`_bit_codes` (0, 1, or above 1 for a value that is neither), the reward into ``rec[s, slot, 0]``.

    Validated before anything is written; codes above 1 give errors 2 (obs) and 3 (next_obs). O(N D).
    """
    n = groups.shape[0]
    num_groups = rec.shape[0]
    for k in range(n):
        if groups[k] < 0 or groups[k] >= num_groups:
            return 1, k
        for j in range(d):
            if obs[k, j] > 1:
                return 2, k
            if next_obs[k, j] > 1:
                return 3, k
        if not np.isfinite(rewards[k]):
            return 4, k
        if steps[k] < 1:
            return 5, k
    for k in range(n):
        s = groups[k]
        row = obs_rec[s, cursor[s]]
        src = obs[k]
        for j in range(d):
            row[j] = src[j]
        src = next_obs[k]
        for j in range(d):
            row[d + j] = src[j]
        rec[s, cursor[s], 0] = rewards[k]
        slots[k] = _place(meta, cursor, size, s, actions[k], steps[k], terminated[k])
    return 0, -1


@njit(cache=True)
def _bit_codes(x, out):
    """``out[k, j]`` uint8: 0 or 1 where ``x[k, j]`` (float [N, D]) is exactly that number, else 2 (NaN too). O(N D)."""
    n, d = x.shape
    for k in range(n):
        for j in range(d):
            v = x[k, j]
            out[k, j] = 0 if v == 0.0 else (1 if v == 1.0 else 2)


def _as_bits(x: Any, n: int, d: int, field: str) -> np.ndarray:
    """``x`` as uint8 [n, d] codes for :func:`_write_bits_kernel`: a bool array's own bytes (no copy), else
    :func:`_bit_codes` of its values, compared in their own type (an integer type through float64, which is
    exact here: only 0 and 1 become 0.0 and 1.0). Dtypes other than bool, integer and float are refused."""
    a = np.asarray(x)
    if a.dtype == np.bool_:
        return np.ascontiguousarray(a).reshape(n, d).view(np.uint8)
    if a.dtype.kind not in "iuf":
        raise ValueError(f"add: {field} must be booleans or the numbers 0 and 1 (obs_dtype bool), got dtype {a.dtype}")
    if a.dtype != np.float32 and a.dtype != np.float64:
        a = a.astype(np.float64)
    out = np.empty((n, d), dtype=np.uint8)
    _bit_codes(np.ascontiguousarray(a).reshape(n, d), out)
    return out


@njit(cache=True)
def gather_rows(
    obs_rec, rec, reward_col, meta, d, indices, out_obs, out_act, out_rew, out_nobs, out_term, out_steps, out_gen
):
    """Copy the slots ``indices`` int64 [S, B] (slot of group s) into the outputs.

    ``obs_rec``, ``rec``, ``reward_col``: the storage's (either layout; a bool layout's
    0/1 bytes become float32 0/1). Output shapes: ``out_obs``/``out_nobs`` float32
    [S, B, D]; the others [S, B]; all C-contiguous. Each row is copied through 1-D
    views with loops over their range, which the compiler vectorises (indexing by
    computed flat positions keeps a copy scalar). O(S B D).
    """
    num_groups, b = indices.shape
    for s in range(num_groups):
        for k in range(b):
            slot = indices[s, k]
            row = obs_rec[s, slot]
            src, dst = row[:d], out_obs[s, k]
            for j in range(d):
                dst[j] = src[j]
            src, dst = row[d : 2 * d], out_nobs[s, k]
            for j in range(d):
                dst[j] = src[j]
            out_rew[s, k] = rec[s, slot, reward_col]
            m = meta[s, slot]
            out_act[s, k] = m[ACTION]
            out_steps[s, k] = m[STEPS]
            out_term[s, k] = m[TERMINATED] != 0
            out_gen[s, k] = m[GENERATION]


@njit(cache=True)
def touch_rows(obs_rec, rec, reward_col, meta, indices):
    """Load one value from every cache line of the rows ``indices`` [S, B]; returns their sum.

    Nothing depends on these loads, so the out-of-order core issues the misses
    of many rows at once; the copy that follows then hits cache. Without it a
    random gather of 256 rows was ~3x slower (each row's copy is long enough
    that only two or three rows' misses fit in the reorder window).
    ``indices`` int64 [S, B]; O(S B W / L) loads (L = 16 floats or 64 bytes of
    ``obs_rec`` per line), plus the reward's and the metadata's; no stores. The
    steps are literals: a step computed from the itemsize made the pass ~1.7x slower.
    """
    num_groups, b = indices.shape
    w = obs_rec.shape[2]
    touch = 0.0
    for s in range(num_groups):
        for k in range(b):
            i = indices[s, k]
            if obs_rec.itemsize == 1:
                for c in range(0, w, 64):
                    touch += obs_rec[s, i, c]
            else:
                for c in range(0, w, 16):
                    touch += obs_rec[s, i, c]
            touch += rec[s, i, reward_col]
            touch += meta[s, i, 0]
    return touch


@njit(cache=True)
def _gather_kernel(
    obs_rec, rec, reward_col, meta, d, indices, out_obs, out_act, out_rew, out_nobs, out_term, out_steps, out_gen
):
    """Gather rows ``indices`` int64 [S, B] (slots of each group). O(S B D).

    Returns the touch-pass sum (so the compiler keeps those loads).
    """
    touch = touch_rows(obs_rec, rec, reward_col, meta, indices)
    gather_rows(
        obs_rec, rec, reward_col, meta, d, indices, out_obs, out_act, out_rew, out_nobs, out_term, out_steps, out_gen
    )
    return touch


def slot_bytes(obs_dim: int, obs_dtype: Any = np.float32) -> int:
    """Bytes one slot takes: ``4 W + 32`` (float32 layout), ``W + 4 + 32`` (bool layout, ``W`` in bytes)."""
    d = int(obs_dim)
    if check_obs_dtype(obs_dtype) == np.bool_:
        return _byte_row_width(d) + 4 + 8 * _META_WIDTH
    return 4 * _row_width(d) + 8 * _META_WIDTH


def storage_bytes(num_groups: int, capacity: int, obs_dim: int, obs_dtype: Any = np.float32) -> int:
    """Bytes a :class:`RingStorage` of that size and ``obs_dtype`` allocates: ``S * C *`` :func:`slot_bytes`."""
    return int(num_groups) * int(capacity) * slot_bytes(obs_dim, obs_dtype)


class RingStorage:
    """``S`` preallocated ring buffers of ``capacity`` transitions each.

    ``obs_dtype`` float32 (default) or bool picks the layout (module docstring);
    with bool, ``add`` refuses observations with an element other than 0 or 1.
    Memory: ``S * capacity *`` :func:`slot_bytes`, allocated once. ``add`` is
    O(N D); the oldest slot of a full ring is overwritten first.
    """

    def __init__(self, num_groups: int, capacity: int, obs_shape: tuple[int, ...], obs_dtype: Any = np.float32) -> None:
        if num_groups < 1:
            raise ValueError(f"num_groups must be >= 1, got {num_groups}")
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.obs_dtype = check_obs_dtype(obs_dtype)
        self.num_groups = int(num_groups)
        self.capacity = int(capacity)
        self.obs_shape = tuple(int(x) for x in obs_shape)
        self.obs_dim = int(np.prod(self.obs_shape, dtype=np.int64))
        if self.obs_dim < 1:
            raise ValueError(f"obs_shape must have at least one element, got {obs_shape}")
        self._bits = self.obs_dtype == np.bool_
        d = self.obs_dim
        #: Width of ``obs_rec``'s rows, in its elements (floats, or bytes in the bool layout).
        self.row_width = _byte_row_width(d) if self._bits else _row_width(d)
        #: Column of ``rec`` holding the reward.
        self.reward_col = 0 if self._bits else 2 * d
        need = storage_bytes(self.num_groups, self.capacity, d, self.obs_dtype)
        limit = memory_limit()
        if need > limit:
            raise ValueError(
                f"capacity {self.capacity}: the replay storage needs {format_bytes(need)} "
                f"({self.num_groups} group(s) x {self.capacity} slots x "
                f"{need // (self.num_groups * self.capacity)} bytes), more than the "
                f"{format_bytes(limit)} of memory here"
            )
        shape = (self.num_groups, self.capacity)
        try:
            if self._bits:
                self.obs_rec = aligned_full(shape + (self.row_width,), 0, np.uint8)
                self.rec = aligned_full(shape + (1,), 0.0, np.float32)
            else:
                self.rec = aligned_full(shape + (self.row_width,), 0.0, np.float32)
                self.obs_rec = self.rec
            self.meta = aligned_full(shape + (_META_WIDTH,), 0, np.int64)
        except MemoryError:
            raise ValueError(
                f"capacity {self.capacity}: cannot allocate the replay storage's {format_bytes(need)}"
            ) from None
        self.cursor = np.zeros(self.num_groups, dtype=np.int64)
        self.size = np.zeros(self.num_groups, dtype=np.int64)

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays holding the transitions (``rec``, ``obs_rec`` if separate, ``meta``)."""
        extra = 0 if self.obs_rec is self.rec else self.obs_rec.nbytes
        return int(self.rec.nbytes + extra + self.meta.nbytes)

    def as_obs(self, x: Any) -> np.ndarray:
        """``x`` as the array :meth:`add` takes: float32 in the float32 layout; unconverted in the bool one,
        where :meth:`add` checks every element is 0 or 1 in the array's own type."""
        return np.asarray(x) if self._bits else np.asarray(x, dtype=np.float32)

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
        """Write ``N`` transitions; returns the int64 [N] slots written (per group).

        A bad row (group, NaN/inf, steps < 1, with bool an element that is not 0 or 1)
        raises one ValueError before anything is written.
        """
        n = groups.shape[0]
        d = self.obs_dim
        if self._bits:
            obs2 = _as_bits(obs, n, d, "obs")
            nobs2 = _as_bits(next_obs, n, d, "next_obs")
        else:
            obs2 = np.ascontiguousarray(obs, dtype=np.float32).reshape(n, d)
            nobs2 = np.ascontiguousarray(next_obs, dtype=np.float32).reshape(n, d)
        slots = np.empty(n, dtype=np.int64)
        rest = (
            np.ascontiguousarray(groups, dtype=np.int64),
            obs2,
            np.ascontiguousarray(actions, dtype=np.int64).reshape(n),
            np.ascontiguousarray(rewards, dtype=np.float32).reshape(n),
            nobs2,
            np.ascontiguousarray(terminated, dtype=np.bool_).reshape(n),
            np.ascontiguousarray(steps, dtype=np.int64).reshape(n),
            slots,
        )
        if self._bits:
            code, row = _write_bits_kernel(self.obs_rec, self.rec, self.meta, self.cursor, self.size, d, *rest)
        else:
            code, row = _write_kernel(self.rec, self.meta, self.cursor, self.size, d, *rest)
        if code:
            if self._bits and code in (2, 3):
                field, src, codes = ("obs", obs, obs2) if code == 2 else ("next_obs", next_obs, nobs2)
                value = np.asarray(src).reshape(n, d)[row, int(np.argmax(codes[row] > 1))]
                raise ValueError(f"add: {field} must be 0 or 1 (obs_dtype bool), got {value.item()!r} (row {row})")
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
            self.obs_rec,
            self.rec,
            self.reward_col,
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

    def transition_rows(self, s: int, n: int) -> np.ndarray:
        """float32 [n, 2D + 1]: ``obs``, ``next_obs``, ``reward`` of group ``s``'s first ``n`` slots.

        A view of ``rec`` in the float32 layout, a float32 copy in the bool one.
        """
        d = self.obs_dim
        if not self._bits:
            return self.rec[s, :n, : 2 * d + 1]
        out = np.empty((n, 2 * d + 1), dtype=np.float32)
        out[:, : 2 * d] = self.obs_rec[s, :n, : 2 * d]
        out[:, 2 * d] = self.rec[s, :n, 0]
        return out

    def generations_of(self, indices: np.ndarray) -> np.ndarray:
        """Current generation of slots ``indices`` [S, B] (int64 [S, B])."""
        s = np.arange(indices.shape[0])[:, None]
        return self.meta[s, indices, GENERATION]
