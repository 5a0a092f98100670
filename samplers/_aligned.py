"""Cache-line aligned array allocation.

numpy only guarantees 16-byte alignment; the sum tree reads eight children per
level and the storage reads one metadata record per sample, and both layouts
are sized so that one such read is one 64-byte cache line. That only holds if
the first element sits on a line boundary, hence this helper.
"""

from __future__ import annotations

import os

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
    zero = np.array(fill, dtype=dtype).tobytes() == bytes(dtype.itemsize)
    # A zero fill comes from calloc: the pages are mapped zeroed and touched only when first written.
    raw = (np.zeros if zero else np.empty)(nbytes + CACHE_LINE, dtype=np.uint8)
    start = (-raw.ctypes.data) % CACHE_LINE
    arr = raw[start : start + count * dtype.itemsize].view(dtype).reshape(shape)
    if not zero:
        arr[...] = fill
    return arr


def memory_limit() -> int:
    """Bytes of memory this process may use: physical RAM, or the cgroup limit when lower.

    Allocations past it would not fail at once (Linux overcommits, and filling the
    array touches every page), the kernel's OOM killer would end the process later;
    callers refuse such sizes up front instead.
    """
    try:
        limit = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        limit = 1 << 62
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = open(path).read().strip()
        except OSError:
            continue
        if text.isdigit():
            limit = min(limit, int(text))
    return limit


def format_bytes(n: float) -> str:
    """``1536`` -> ``"1.5 KiB"``; binary units up to EiB."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024:
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} EiB"
