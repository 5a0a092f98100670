"""Column sums of ``[S, N, C]`` float32 arrays in the order of torch's CPU ``x.sum(dim=1)``: the bias gradients.

A bias gradient is the sum of its layer's output gradient over the batch rows
(``agents.qnet.backward`` takes it with ``torch.sum``). :func:`column_sums_into` gives the
same float32 values bit for bit, inside numba (``agents.mkl_mlp``'s backward pass), because
it adds in the order torch's reduction kernel (ATen ``cascade_sum``, an outer reduction
over contiguous columns) uses:

- columns ``[0, wide)`` (whole blocks of four vectors) sum the rows in chunks of
  ``2**p`` (``p = max(4, ceil(log2 N) // 4)``): each chunk in a running sum, the chunk
  sums carried up a four-level cascade (a level passes its sum on when its count of
  inputs fills ``2**p``), the levels added at the end, lowest first, onto the rows left
  over after the last whole chunk;
- the other columns first split the rows into four interleaved partial sums (row
  ``4i + k`` into partial ``k``, each partial summed by the same cascade over its
  ``N // 4`` rows), add the ``N mod 4`` last rows onto partial 0, then add partials
  1, 2, 3 onto it.

``wide`` is ``C`` rounded down to a multiple of ``4 V`` when ``C >= V`` (``V`` = float
lanes of torch's vector unit: 8 on AVX2 and the default build, 16 on AVX-512), else
``C`` rounded down to a multiple of 4. ``C = 1`` is not matched (torch reduces a single
column as a contiguous row, another kernel; ``agents.mkl_mlp`` leaves such layers to
torch). Each sum is stored as ``0 + s`` (torch fills the
output with zeros and accumulates into it). The layout rule is what torch 2.x does on
these CPUs; ``agents.learner`` compares the first backward pass of every shape with
``agents.qnet``'s and keeps qnet for the run if they differ.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit

_LEVELS = 4


def vector_lanes() -> int:
    """Float32 lanes of the vector kernels torch dispatches to on this CPU."""
    cap = str(torch.backends.cpu.get_cpu_capability()).upper()
    return 16 if "AVX512" in cap else 8


def wide_columns(c: int, lanes: int) -> int:
    """How many leading columns torch sums by the plain cascade (the rest: four interleaved partials)."""
    if c >= lanes:
        return (c // (4 * lanes)) * 4 * lanes
    return (c // 4) * 4


@njit(cache=True, inline="always")
def _ceil_log2(x):
    """ATen's ``CeilLog2``: 1 for x <= 2, else ceil(log2 x)."""
    if x <= 2:
        return 1
    n = 0
    v = x - 1
    while v > 0:
        v >>= 1
        n += 1
    return n


@njit(inline="always")
def _add_row(acc, row, c0, c1):  # pragma: no cover - numba
    """``acc[c] += row[c]`` for c in [c0, c1) (float32, each column on its own)."""
    for c in range(c0, c1):
        acc[c] = acc[c] + row[c]


@njit(cache=True)
def _cascade_rows(x, s, first, stride, count, c0, c1, acc):  # pragma: no cover - numba
    """Per column c in [c0, c1): the cascade sum of ``x[s, first + i * stride, c]`` over i < count, into ``acc[0]``.

    ``acc`` float32 [_LEVELS, >= c1] scratch, level 0 left holding the sums; each column
    is summed on its own, the inner loops run over contiguous columns (vectorised lane
    by lane, which keeps every column's order). The cascade: chunks of ``2**p`` rows in
    a running sum, chunk sums carried up the levels, levels added lowest first.
    """
    power = max(4, _ceil_log2(count) // _LEVELS)
    step = 1 << power
    mask = step - 1
    zero = np.float32(0.0)
    for lv in range(_LEVELS):
        for c in range(c0, c1):
            acc[lv, c] = zero
    a0 = acc[0]
    i = 0
    while i + step <= count:
        for _ in range(step):
            _add_row(a0, x[s, first + i * stride], c0, c1)
            i += 1
        for lv in range(1, _LEVELS):
            hi_ = acc[lv]
            lo_ = acc[lv - 1]
            for c in range(c0, c1):
                hi_[c] = hi_[c] + lo_[c]
                lo_[c] = zero
            if (i & (mask << (lv * power))) != 0:
                break
    while i < count:
        _add_row(a0, x[s, first + i * stride], c0, c1)
        i += 1
    for lv in range(1, _LEVELS):
        _add_row(a0, acc[lv], c0, c1)


@njit(cache=True)
def _column_sums(x, wide, out, acc, parts):  # pragma: no cover - numba
    """``out[s, 0, c]`` = torch's ``x.sum(dim=1)`` of float32 ``x [S, N, C]``; see the module docstring.

    ``acc`` float32 [_LEVELS, >= C], ``parts`` float32 [4, >= C] scratch.
    """
    n_seeds, n, cols = x.shape
    zero = np.float32(0.0)
    quads = n // 4
    for s in range(n_seeds):
        dst = out[s, 0]
        if wide > 0:
            _cascade_rows(x, s, 0, 1, n, 0, wide, acc)
            for c in range(wide):
                dst[c] = zero + acc[0, c]
        if wide < cols:
            for k in range(4):
                _cascade_rows(x, s, k, 4, quads, wide, cols, acc)
                pk = parts[k]
                a0 = acc[0]
                for c in range(wide, cols):
                    pk[c] = a0[c]
            p0 = parts[0]
            for r in range(4 * quads, n):
                _add_row(p0, x[s, r], wide, cols)
            for c in range(wide, cols):
                dst[c] = zero + (((p0[c] + parts[1, c]) + parts[2, c]) + parts[3, c])


@njit(cache=True)
def column_sums_into(xs, wides, outs):  # pragma: no cover - numba
    """:func:`_column_sums` of every array of the tuple ``xs`` into ``outs`` (``wides[l]`` per array)."""
    cols = 1
    for i in range(len(xs)):
        cols = max(cols, xs[i].shape[2])
    acc = np.empty((_LEVELS, cols), np.float32)
    parts = np.empty((4, cols), np.float32)
    for i in range(len(xs)):
        _column_sums(xs[i], wides[i], outs[i], acc, parts)
