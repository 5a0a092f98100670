"""Cache-line aligned buffers: alignment, shape and fill, zero fills included."""

from __future__ import annotations

import numpy as np
import pytest

from perdpp.samplers._aligned import CACHE_LINE, aligned_full


@pytest.mark.parametrize(
    ("shape", "fill", "dtype"),
    [
        ((3, 7, 5), 0.0, np.float32),
        ((2, 9), 0, np.int64),
        ((4, 3), np.inf, np.float64),
        ((5,), -0.0, np.float64),
        ((2, 2), 7, np.int64),
        ((0, 3), 0.0, np.float32),
    ],
)
def test_aligned_and_filled(shape: tuple[int, ...], fill: float, dtype: type) -> None:
    a = aligned_full(shape, fill, dtype)
    assert a.shape == shape and a.dtype == np.dtype(dtype) and a.flags.c_contiguous
    assert a.size == 0 or a.ctypes.data % CACHE_LINE == 0  # (an empty view has no meaningful address)
    want = np.full(shape, fill, dtype)
    assert a.tobytes() == want.tobytes()  # bit for bit: -0.0 stays -0.0
    a[...] = 1  # writable
