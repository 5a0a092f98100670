"""Cache-line aligned array allocation.

numpy only guarantees 16-byte alignment; the sum tree reads eight children per
level and the storage reads one metadata record per sample, and both layouts
are sized so that one such read is one 64-byte cache line. That only holds if
the first element sits on a line boundary, hence this helper.
"""

from __future__ import annotations

import numpy as np

CACHE_LINE = 64


def aligned_full(shape: tuple[int, ...], fill: float | int, dtype: np.dtype | type) -> np.ndarray:
    """Return a C-contiguous array of ``shape`` filled with ``fill``, 64-byte aligned.

    The array is a view into a slightly larger byte buffer (at most 63 bytes
    more), which the view keeps alive.
    """
    dtype = np.dtype(dtype)
    count = int(np.prod(shape, dtype=np.int64))
    nbytes = max(count, 1) * dtype.itemsize
    raw = np.empty(nbytes + CACHE_LINE, dtype=np.uint8)
    start = (-raw.ctypes.data) % CACHE_LINE
    arr = raw[start : start + count * dtype.itemsize].view(dtype).reshape(shape)
    arr[...] = fill
    return arr
