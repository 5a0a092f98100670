"""A vectorisable float64 ``exp`` for the kernel rows of the greedy MAP.

numba lowers ``np.exp`` in a loop to one libm call per element (no SVML
here), which was a third of greedy_map's time. This version is plain
arithmetic plus integer ops on the bit patterns, so LLVM turns the loops into
SIMD code: within about 1 ulp of libm on the range used.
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
# exp(r) ~ 1 + r + r^2 g(r) on |r| <= ln2/2: g is the degree-9 Chebyshev fit
# (mpmath.chebyfit, 50 digits) of (exp(r) - 1 - r) / r^2, highest degree
# first; fit error 1.1e-16 on g, i.e. ~1e-17 relative on exp. Two terms fewer
# than the degree-13 Taylor polynomial for the same accuracy.
_G9 = 2.510038549551032e-08
_G8 = 2.7620088445409746e-07
_G7 = 2.7557268459997064e-06
_G6 = 2.4801521295954376e-05
_G5 = 0.00019841269863053618
_G4 = 0.0013888888917213717
_G3 = 0.008333333333330062
_G2 = 0.04166666666662413
_G1 = 0.16666666666666669
_G0 = 0.5000000000000001


# Inlined into the caller's loop (numba IR inlining), so it takes the caller's
# fastmath flags; callers use "contract" (FMA) only.
@njit(inline="always")
def exp_nonpositive_scalar(x):
    """``exp(x)`` for ``x <= 0`` (below -700 gives ~1e-304), branch-free so loops calling it vectorise.

    Cody-Waite reduction ``x = k ln2 + r``, ``|r| <= ln2/2``, a degree-11
    polynomial for ``exp(r)`` (error ~1e-17 relative before rounding), then
    ``2**k`` added to the exponent bits (exact: the result stays normal).
    """
    v = max(x, _LOW)
    t = v * _LOG2E + _SHIFTER
    k = t - _SHIFTER
    r = (v - k * _LN2_HI) - k * _LN2_LO
    p = _G9
    p = p * r + _G8
    p = p * r + _G7
    p = p * r + _G6
    p = p * r + _G5
    p = p * r + _G4
    p = p * r + _G3
    p = p * r + _G2
    p = p * r + _G1
    p = p * r + _G0
    p = p * r + 1.0
    p = p * r + 1.0
    bits = np.float64(p).view(np.int64) + ((np.float64(t).view(np.int64) - _SHIFTER_BITS) << 52)
    return np.int64(bits).view(np.float64)


# "contract" only: lets LLVM fuse a*b+c into one FMA (the Horner steps), with
# no reassociation or NaN/inf assumptions.
@njit(cache=True, fastmath={"contract"})
def exp_nonpositive(x, out):
    """``out[j] = exp(x[j])`` for ``x[j] <= 0`` (values below -700 give ~1e-304).

    ``x``, ``out``: float64 [K], contiguous; ``out`` may be ``x``. The array form
    of :func:`exp_nonpositive_scalar`. O(K), one pass, no allocation.
    """
    for j in range(x.shape[0]):
        out[j] = exp_nonpositive_scalar(x[j])
