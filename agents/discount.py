"""Powers of the discount factor, the same on every CPU.

``gamma ** k`` through a libm's ``pow`` (numpy's, torch's, Python's ``**``) may round
differently on different CPUs: glibc picks an FMA or a plain code path at load time and
numpy calls its own SIMD ``power`` on AVX-512 machines. The powers are instead products:
``p_0 = 1``, ``p_k = p_{k-1} * gamma`` in float64, each product one IEEE rounding.
"""

from __future__ import annotations

import numpy as np


def gamma_powers(gamma: float, n: int) -> np.ndarray:
    """float64 ``[n]``: ``gamma ** k`` for ``k = 0 .. n - 1`` as repeated float64 products."""
    out = np.empty(n, np.float64)
    p = 1.0
    for k in range(n):
        out[k] = p
        p *= float(gamma)
    return out
