"""A vectorisable float64 ``exp`` for the kernel rows of the greedy MAP.

numba lowers ``np.exp`` in a loop to one libm call per element (no SVML
here), which was a third of greedy_map's time. This version is plain
arithmetic plus integer ops on a bit view, so LLVM turns the loops into SIMD
code: about 3x faster, within 2 ulp of libm on the range used.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
# Adding 1.5 * 2**52 rounds to an integer and leaves it in the low mantissa bits.
_SHIFTER = 6755399441055744.0
_SHIFTER_BITS = 0x4338000000000000
# Below this the result would leave the normal range (the bit trick needs a
# normal result); exp(-700) ~ 1e-304 is 0 for every purpose of a kernel value.
_LOW = -700.0


# "contract" only: lets LLVM fuse a*b+c into one FMA (the Horner steps), with
# no reassociation or NaN/inf assumptions.
@njit(cache=True, fastmath={"contract"})
def exp_nonpositive(x, out, scratch):
    """``out[j] = exp(x[j])`` for ``x[j] <= 0`` (values below -700 give ~1e-304).

    ``x``, ``out``, ``scratch``: float64 [K], contiguous; ``out`` may be ``x``.
    Cody-Waite reduction ``x = k ln2 + r``, ``|r| <= ln2/2``, a degree-13
    Taylor polynomial for ``exp(r)`` (error < 2e-16 relative), then ``2**k``
    added to the exponent bits. O(K), two passes, no allocation.
    """
    n = x.shape[0]
    sbits = scratch.view(np.int64)
    obits = out.view(np.int64)
    for j in range(n):
        v = max(x[j], _LOW)
        t = v * _LOG2E + _SHIFTER
        scratch[j] = t
        k = t - _SHIFTER
        r = (v - k * _LN2_HI) - k * _LN2_LO
        p = 1.0 / 6227020800.0
        p = p * r + 1.0 / 479001600.0
        p = p * r + 1.0 / 39916800.0
        p = p * r + 1.0 / 3628800.0
        p = p * r + 1.0 / 362880.0
        p = p * r + 1.0 / 40320.0
        p = p * r + 1.0 / 5040.0
        p = p * r + 1.0 / 720.0
        p = p * r + 1.0 / 120.0
        p = p * r + 1.0 / 24.0
        p = p * r + 1.0 / 6.0
        p = p * r + 0.5
        p = p * r + 1.0
        p = p * r + 1.0
        out[j] = p
    for j in range(n):
        obits[j] = obits[j] + ((sbits[j] - _SHIFTER_BITS) << 52)
