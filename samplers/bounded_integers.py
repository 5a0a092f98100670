"""Bounded integer draws for S generators at once, equal to ``Generator.integers`` draw for draw.

``rng.integers(0, high, size=n)`` (int64, ``endpoint=False``) costs about 12 us a call,
most of it Python-level argument handling around a few nanoseconds of arithmetic per
draw; a lockstep group calls it once per seed per update. Here each generator's raw
64-bit outputs come from one ``bit_generator.random_raw`` call and a numba kernel turns
them into draws with NumPy's own algorithm (``random_bounded_uint64_fill`` in NumPy's
``distributions.c``, for a range of at most 2**32 - 1 values):

- 32-bit values come from the bit generator's ``next_uint32``: for PCG64 the low half of
  a 64-bit output, its high half kept in the generator's state (``has_uint32``,
  ``uinteger``) for the next 32-bit request, in this call or a later one;
- each value ``v`` gives ``(v * high) >> 32`` unless the low 32 bits of that product fall
  below ``(2**32 - high) % high`` (Lemire's rejection); then the next value is tried.

The kept half is read from and written back to the PCG64 state in place, through a view of
the state struct that NumPy's ``bit_generator.ctypes.state_address`` points to; the view is
checked against ``bit_generator.state`` when it is made, and a generator it cannot be made
for (another bit generator, another layout) is served by ``rng.integers`` itself, as is a
range NumPy handles otherwise (``high`` of 1, or above 2**32 - 1). So the draws, and the
generator's state afterwards, are those of ``rng.integers``.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence

import numpy as np
from numba import njit

_LOW32 = np.uint64(0xFFFFFFFF)
_MAX_FAST_HIGH = 0xFFFFFFFF  # ranges of up to 2**32 - 1 values take the 32-bit Lemire path
_HAS, _KEPT = 2, 3  # uint32 words of NumPy's pcg64_state: {pcg64_random_t *, int has_uint32, uint32_t uinteger}


@njit(cache=True)
def _lemire_row(raw, high, has_kept, kept, out):  # pragma: no cover - numba
    """Fill ``out`` [n] from a kept 32-bit value (if ``has_kept``) then the raw outputs ``raw`` [L].

    ``2 <= high <= 2**32 - 1``. The 32-bit values are ``kept`` first (when ``has_kept``), then
    the low and the high half of ``raw[0]``, of ``raw[1]``, ... Returns the number of halves
    of ``raw`` used, or -1 if ``raw`` ran out.
    """
    rng_excl = np.uint64(high)
    threshold = (np.uint64(0xFFFFFFFF) - (rng_excl - np.uint64(1))) % rng_excl
    n_halves = 2 * raw.shape[0]
    t = -1 if has_kept else 0  # -1: the kept value comes first
    for i in range(out.shape[0]):
        while True:
            if t < 0:
                v = np.uint64(kept)
            elif t >= n_halves:
                return -1
            else:
                word = raw[t >> 1]
                v = (word >> np.uint64(32)) if (t & 1) else (word & _LOW32)
            t += 1
            m = v * rng_excl
            if (m & _LOW32) >= threshold:  # (leftover >= high implies leftover >= threshold)
                break
        out[i] = np.int64(m >> np.uint64(32))
    return max(t, 0)


def _kept_half_view(rng: np.random.Generator) -> np.ndarray | None:
    """uint32 [4] view of ``rng``'s PCG64 state struct (words 2, 3: has_uint32, uinteger), or None.

    None where that cannot be had safely: another bit generator, or a struct whose words do not
    follow what ``bit_generator.state`` says for two different settings of the kept half.
    """
    bits = rng.bit_generator
    if type(bits) is not np.random.PCG64:
        return None
    words = np.ctypeslib.as_array((ctypes.c_uint32 * 4).from_address(bits.ctypes.state_address))
    saved = bits.state
    try:
        for has, value in ((1, 0xA5A5F00D), (0, 0x0BADCAFE)):
            bits.state = {**saved, "has_uint32": has, "uinteger": value}
            if int(words[_HAS]) != has or int(words[_KEPT]) != value:
                return None
    finally:
        bits.state = saved
    if int(words[_HAS]) != saved["has_uint32"] or int(words[_KEPT]) != saved["uinteger"]:
        return None
    return words


@njit(cache=True)
def _lemire_rows(raws, highs, words, out, ran_out):  # pragma: no cover - numba
    """:func:`_lemire_row` for every generator ``s``: raw outputs ``raws[s]``, state words ``words[s]``.

    Writes the kept half back into ``words[s]`` as ``next_uint32`` would leave it; a row whose raw
    outputs ran out is marked in ``ran_out[s]`` and its state left alone (the caller redoes it).
    """
    for s in range(out.shape[0]):
        w = words[s]
        has_kept = w[_HAS] != 0
        used = _lemire_row(raws[s], highs[s], has_kept, w[_KEPT], out[s])
        if used < 0:
            ran_out[s] = True
            continue
        ran_out[s] = False
        if used:
            w[_KEPT] = np.uint32(raws[s][(used - 1) >> 1] >> np.uint64(32))
            w[_HAS] = used & 1
        elif has_kept:
            w[_HAS] = 0


@njit(cache=True)
def _all_in(highs, lo, hi):  # pragma: no cover - numba
    """Whether every entry of ``highs`` lies in ``[lo, hi]``."""
    for h in highs:
        if h < lo or h > hi:
            return False
    return True


class BoundedIntegers:
    """``draw(highs, count)`` for a fixed list of generators (the views on their states are made once)."""

    def __init__(self, rngs: Sequence[np.random.Generator]) -> None:
        self.rngs = list(rngs)
        self._bits = [r.bit_generator for r in self.rngs]  # the state views point into these
        kept = [_kept_half_view(r) for r in self.rngs]
        self._kept = kept
        self._words = tuple(kept) if all(w is not None for w in kept) else None
        self._ran_out = np.zeros(len(self.rngs), dtype=np.bool_)

    def draw(self, highs: np.ndarray, count: int, out: np.ndarray | None = None) -> np.ndarray:
        """int64 ``[S, count]``: row ``s`` is ``rngs[s].integers(0, highs[s], size=count)``, draw for draw.

        ``highs[s] >= 1``. Leaves every generator in the state ``integers`` would.
        """
        if out is None:
            out = np.empty((len(self.rngs), count), dtype=np.int64)
        words = self._words
        highs = np.ascontiguousarray(highs, dtype=np.int64)
        if words is not None and count > 0 and _all_in(highs, 2, _MAX_FAST_HIGH):
            if count & 1:  # a kept half saves a raw output only for an odd count
                raws = tuple(
                    bits.random_raw((count - int(w[_HAS] != 0) + 1) >> 1, output=True)
                    for bits, w in zip(self._bits, words)
                )
            else:
                raws = tuple(bits.random_raw(count >> 1, output=True) for bits in self._bits)
            _lemire_rows(raws, highs, words, out, self._ran_out)
            if self._ran_out.any():  # rare: rejections used up a row's raw outputs
                for s in np.flatnonzero(self._ran_out):
                    self._row(s, int(highs[s]), count, out, raws[s])
            return out
        for s in range(len(self.rngs)):
            self._row(s, int(highs[s]), count, out, None)
        return out

    def _row(self, s: int, high: int, count: int, out: np.ndarray, raw: np.ndarray | None) -> None:
        """Row ``s`` alone; ``raw``: outputs already drawn for it (the state words not yet updated)."""
        words = self._kept[s]
        if high == 1:
            out[s] = 0  # NumPy draws nothing for a range of one value
            return
        if words is None or not 2 <= high <= _MAX_FAST_HIGH or count == 0:
            out[s] = self.rngs[s].integers(0, high, size=count)
            return
        has_kept = bool(words[_HAS])
        kept = int(words[_KEPT])
        bits = self._bits[s]
        if raw is None:
            raw = bits.random_raw((count - has_kept + 1) >> 1, output=True)
        used = _lemire_row(raw, high, has_kept, kept, out[s])
        while used < 0:  # rejections used up the halves: one more raw output, then again from the start
            raw = np.append(raw, bits.random_raw(1, output=True))
            used = _lemire_row(raw, high, has_kept, kept, out[s])
        # The state next_uint32 would leave: the last output's high half kept if only its low half was used.
        if used:
            words[_KEPT] = np.uint32(int(raw[(used - 1) >> 1]) >> 32)
            words[_HAS] = used & 1
        elif has_kept:
            words[_HAS] = 0


def integers_below(rngs: Sequence[np.random.Generator], highs: np.ndarray, count: int) -> np.ndarray:
    """One-off :meth:`BoundedIntegers.draw` (a sampler keeps a :class:`BoundedIntegers` instead)."""
    return BoundedIntegers(rngs).draw(highs, count)
