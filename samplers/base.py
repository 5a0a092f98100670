"""The contract between the storage and a sampling rule, and parameter checks.

A rule (``Sampler`` subclass) is always grouped: it serves ``S`` independent
buffers that share one :class:`~samplers.storage.RingStorage` and are driven in
lockstep, each with its own ``np.random.Generator``. A single buffer is the
case ``S = 1`` (see :class:`samplers.ReplayBuffer`). Each rule lists its
parameters, with defaults, as a frozen dataclass ``Params``; those field names
are the config keys ``sampler.<name>``.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numba import njit

from perdpp.samplers.batch import Batch
from perdpp.samplers.storage import RingStorage

#: Grouped TD callback: candidate Batch [S, K, ...] -> |TD error| array [S, K].
GroupTdFn = Callable[[Batch], np.ndarray]


@dataclass(frozen=True)
class NoParams:
    """A rule without parameters."""


def check_real(
    name: str, value: Any, low: float | None = None, high: float | None = None, low_open: bool = False
) -> float:
    """``value`` as a finite float within ``[low, high]`` (``(low, high]`` if ``low_open``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if low is not None and (v <= low if low_open else v < low):
        raise ValueError(f"{name} must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and v > high:
        raise ValueError(f"{name} must be <= {high}, got {value!r}")
    return v


def check_int(name: str, value: Any, low: int) -> int:
    """``value`` as an int >= ``low``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < low:
        raise ValueError(f"{name} must be >= {low}, got {value!r}")
    return int(value)


def check_choice(name: str, value: Any, options: tuple[str, ...]) -> str:
    """``value`` if it is one of ``options``."""
    if value not in options:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, options))}; got {value!r}")
    return str(value)


@njit(cache=True)
def _int_range(a):  # pragma: no cover - numba
    """``(min, max)`` of a non-empty int64 array in one pass."""
    lo = a[0]
    hi = a[0]
    for i in range(1, a.shape[0]):
        x = a[i]
        lo = x if x < lo else lo
        hi = x if x > hi else hi
    return lo, hi


def check_actions(action: Any, num_actions: int | None) -> np.ndarray:
    """``action`` as int64, refusing floats, bools and strings (``3.5`` must not become 3) and values
    outside ``[0, num_actions)`` (or negative ones when the action count is not known)."""
    a = np.asarray(action)
    if a.dtype.kind not in "iu":
        raise ValueError(f"action must be integers, got {action!r} ({a.dtype})")
    a = a.astype(np.int64, copy=False)
    if a.size:
        lo, hi = _int_range(a.reshape(-1))
        if num_actions is not None and (lo < 0 or hi >= num_actions):
            raise ValueError(f"action must be in [0, {num_actions}), got {lo if lo < 0 else hi}")
        if lo < 0:
            raise ValueError(f"action must be >= 0, got {lo}")
    return a


def check_index_array(indices: Any) -> np.ndarray:
    """Slot indices as int64, refusing floats and bools (``2.7`` must not become slot 2)."""
    a = np.asarray(indices)
    if a.dtype.kind not in "iu":
        raise ValueError(f"indices must be integers (slots from a Batch), got dtype {a.dtype}")
    return np.ascontiguousarray(a, dtype=np.int64)


@njit(cache=True)
def _first_bad(flat):  # pragma: no cover - numba
    """Index of the first entry of ``flat`` that is NaN, infinite or negative; -1 if none. One pass."""
    for i in range(flat.shape[0]):
        x = flat[i]
        if not (x >= 0.0 and x < np.inf):
            return i
    return -1


def check_td(td: np.ndarray) -> None:
    """Reject NaN, infinite or negative TD magnitudes (one clear ValueError)."""
    if isinstance(td, np.ndarray) and td.dtype in (np.float32, np.float64) and td.flags.c_contiguous:
        flat = td.reshape(-1)  # checked in its own precision: no copy
    else:
        flat = np.ascontiguousarray(td, dtype=np.float64).reshape(-1)
    bad = _first_bad(flat) if flat.size else -1
    if bad >= 0:
        first = tuple(int(i) for i in np.unravel_index(bad, np.shape(td)))
        raise ValueError(
            f"td_errors must be finite and >= 0 (pass |delta|); got {np.asarray(td)[first]!r} at position {first}"
        )


@njit(cache=True)
def _indices_in_range(indices, size):  # pragma: no cover - numba
    """Whether every ``indices[s, b]`` (int64 [S, B]) lies in ``[0, size[s])``."""
    for s in range(indices.shape[0]):
        hi = size[s]
        for b in range(indices.shape[1]):
            i = indices[s, b]
            if i < 0 or i >= hi:
                return False
    return True


class Sampler(abc.ABC):
    """A sampling rule over a grouped ring storage.

    Subclasses set ``name`` (the registry key) and ``Params`` and implement
    :meth:`sample`. The base implementations of :meth:`on_add` and
    :meth:`update_priorities` accept and ignore (rules without priorities).
    """

    name: ClassVar[str] = ""
    #: Where the rule comes from (shown by ``perdpp config --list``); empty for a rule without one.
    source: ClassVar[str] = ""
    Params: ClassVar[type] = NoParams
    #: int64 [S, B] after a :meth:`sample` that passed candidates to ``td_fn``: the batch's rows as
    #: positions in that candidate batch (None for other rules, and where a row was not a candidate).
    candidate_rows: np.ndarray | None = None

    def __init__(self, storage: RingStorage, rngs: list[np.random.Generator], params: Any) -> None:
        if len(rngs) != storage.num_groups:
            raise ValueError(f"need one generator per group ({storage.num_groups}), got {len(rngs)}")
        self.storage = storage
        self.rngs = rngs
        self.params = params
        self.samples = 0
        self._ready_for = 0

    def on_add(self, groups: np.ndarray, slots: np.ndarray) -> None:
        """Called after ``storage.add`` wrote transitions to ``slots`` of ``groups`` (int64 [N])."""

    @abc.abstractmethod
    def sample(self, batch_size: int, td_fn: GroupTdFn | None = None) -> Batch:
        """Abstract: return a grouped Batch ``[S, batch_size, ...]``.

        ``td_fn`` is only used by rules that refresh candidate priorities.
        """

    def update_priorities(self, indices: np.ndarray, generations: np.ndarray | None, td_errors: np.ndarray) -> int:
        """Store new priorities from ``|TD|`` magnitudes; returns how many were applied.

        ``indices``/``generations`` int64 [S, B], ``td_errors`` float64 [S, B] (the base
        version, which validates and ignores them and returns 0, takes any float array).
        """
        check_td(td_errors)
        self._check_indices(indices)
        return 0

    def weight_exponent(self) -> float:
        """The exponent ``beta`` of the last :meth:`sample`'s importance weights: ``w ** (1 / beta)`` is the
        full correction of that draw. 1 here (weights 1 for a uniform draw, or an unbiased correction)."""
        return 1.0

    def stats(self) -> dict[str, Any]:
        """Counters; per-group values are arrays [S]."""
        return {"samples": self.samples}

    # helpers shared by the rules -------------------------------------------------

    def _check_indices(self, indices: np.ndarray) -> None:
        if indices.size and not _indices_in_range(
            np.ascontiguousarray(indices, dtype=np.int64).reshape(self.storage.num_groups, -1), self.storage.size
        ):
            raise ValueError("indices out of range of the filled part of the buffer")

    def _check_can_sample(self, batch_size: int, distinct: bool) -> None:
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
        if self._ready_for >= batch_size:  # sizes never shrink: once big enough, always
            return
        smallest = int(self.storage.size.min())
        if smallest == 0:
            empty = int(np.argmin(self.storage.size))
            raise ValueError(f"cannot sample from an empty buffer (group {empty} has no transitions)")
        if distinct and smallest < batch_size:
            raise ValueError(f"{self.name} draws {batch_size} distinct transitions but a buffer holds only {smallest}")
        # A buffer holding n transitions can serve any batch <= n (with
        # replacement any batch once non-empty).
        self._ready_for = smallest if distinct else (1 << 62)

    def _uniforms(self, count: int) -> np.ndarray:
        """float64 [S, count] in [0, 1), row s drawn from group s's generator alone."""
        u = np.empty((self.storage.num_groups, count), dtype=np.float64)
        for s, rng in enumerate(self.rngs):
            rng.random(out=u[s])
        return u
