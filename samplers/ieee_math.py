"""``exp``, ``log`` and ``pow`` in float64 that give the same bits on every x86-64 CPU.

A libm's transcendental functions are not fixed functions of their input across
machines: glibc picks an FMA or a plain code path when it is loaded, numpy calls its
own SIMD ``exp``, ``log`` and ``power`` on AVX-512 machines and libm elsewhere, and
LLVM may contract ``a * b + c`` into an FMA where the CPU has one. These are written
in IEEE additions, multiplications and divisions only (no FMA: numba compiles them
without ``fastmath``, so every operation rounds once, the same everywhere) and integer
operations on the bit patterns.

- :func:`exp_scalar`: Cody-Waite reduction ``x = k ln2 + r`` with ``|r| <= ln2/2``, a
  degree-11 polynomial for ``exp(r)`` (a Chebyshev fit of ``(exp(r) - 1 - r) / r^2``,
  1.1e-16 on the fit), then ``2**k`` added to the exponent bits. Inputs are clamped to
  ``[-700, 709]`` (results ~1e-304 to ~8e307), so the result stays a normal number.
- :func:`log_scalar`: ``x = 2**k m`` with ``m`` in ``[sqrt(2)/2, sqrt(2))``; with
  ``f = m - 1`` and ``s = f / (2 + f)``, ``log(1 + f) = 2 atanh(s)``, whose odd series
  in ``s`` is summed as a polynomial in ``s^2`` (the classic minimax coefficients of
  the BSD libm), and ``k ln2`` added in two parts. For ``x > 0`` finite (subnormals
  scaled first); ``x <= 0`` gives ``-inf``/NaN as a libm would.
- :func:`exp_nonpositive_scalar` / :func:`exp_nonpositive`: the same exp of ``x <= 0``
  with only the lower clamp (the DPP's kernel rows).
- :func:`pow_scalar`: ``exp(a log x)`` for ``x > 0``; about ``|a log x| 2**-53`` relative
  error on top of the two functions' own (within a few ulp where it is used: priorities
  and importance weights).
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
EXP_LOW = -700.0
EXP_HIGH = 709.0
# exp(r) ~ 1 + r + r^2 g(r) on |r| <= ln2/2, g highest degree first.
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
# log(1 + f) = f - f^2/2 + s (f^2/2 + R(s^2)), R(z) = L1 z + L2 z^2 + ... + L7 z^7.
_L1 = 6.666666666666735130e-01
_L2 = 3.999999999940941908e-01
_L3 = 2.857142874366239149e-01
_L4 = 2.222219843214978396e-01
_L5 = 1.818357216161805012e-01
_L6 = 1.531383769920937332e-01
_L7 = 1.479819860511658591e-01
_SQRT2_M_BITS = 0x6A09E667F3BCD  # the mantissa bits of sqrt(2)
_MANT_MASK = 0x000FFFFFFFFFFFFF
_ONE_BITS = 0x3FF0000000000000
_HALF_BITS = 0x3FE0000000000000
_TWO54 = 18014398509481984.0


@njit(inline="always")
def exp_core(v):
    """``exp(v)`` for ``v`` in ``[EXP_LOW, EXP_HIGH]`` (the caller clamps), branch-free so that loops vectorise."""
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


@njit(inline="always")
def exp_scalar(x):
    """``exp(x)``, ``x`` clamped to ``[EXP_LOW, EXP_HIGH]``; NaN stays NaN."""
    return exp_core(min(max(x, EXP_LOW), EXP_HIGH))


@njit(inline="always")
def exp_nonpositive_scalar(x):
    """``exp(x)`` for ``x <= 0`` (below -700 gives ~1e-304), branch-free so loops calling it vectorise: the
    DPP's kernel rows, where numba's ``np.exp`` would be one libm call per element."""
    return exp_core(max(x, EXP_LOW))


@njit(cache=True)
def exp_nonpositive(x, out):
    """``out[j] = exp(x[j])`` for ``x[j] <= 0``; float64 [K] contiguous, ``out`` may be ``x``. O(K), no allocation."""
    for j in range(x.shape[0]):
        out[j] = exp_nonpositive_scalar(x[j])


@njit(inline="always")
def log_scalar(x):
    """Natural log of a float64 ``x > 0`` (``-inf`` at 0, NaN below 0 or for NaN, ``inf`` at ``inf``).

    Written with selects rather than branches, so that loops calling it vectorise.
    """
    sub = x < 2.2250738585072014e-308  # a subnormal is scaled into the normal range first
    xs = x * _TWO54 if sub else x
    bits = np.float64(xs).view(np.int64)
    mant = bits & _MANT_MASK
    big = mant > _SQRT2_M_BITS  # m in [sqrt(2), 2): use m / 2 and k + 1
    k = ((bits >> 52) & 0x7FF) - 1023 + (1 if big else 0) - (54 if sub else 0)
    m = np.int64(mant | (_HALF_BITS if big else _ONE_BITS)).view(np.float64)
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    t1 = w * (_L2 + w * (_L4 + w * _L6))
    t2 = z * (_L1 + w * (_L3 + w * (_L5 + w * _L7)))
    r = t2 + t1
    hfsq = 0.5 * f * f
    dk = np.float64(k)
    out = dk * _LN2_HI - ((hfsq - (s * (hfsq + r) + dk * _LN2_LO)) - f)
    special = -np.inf if x == 0.0 else (x if x == np.inf else np.nan)
    return out if (x > 0.0 and x < np.inf) else special


@njit(inline="always")
def pow_scalar(x, a):
    """``x ** a`` for float64 ``x > 0`` as ``exp(a log x)`` (``x == 0``: 0 for ``a > 0``, 1 for ``a == 0``)."""
    if x == 0.0:
        return 0.0 if a > 0.0 else (1.0 if a == 0.0 else np.inf)
    return exp_scalar(a * log_scalar(x))


# error_model="numpy": no division-by-zero check (there is no zero divisor), which would keep the loop scalar.
@njit(cache=True, error_model="numpy")
def power(x, a, out):
    """``out[...] = x[...] ** a`` elementwise (:func:`pow_scalar`) for float ``x >= 0``; ``out`` any float dtype,
    the shape of ``x`` (C order both). O(size)."""
    xf = x.reshape(x.size)
    of = out.reshape(out.size)
    for j in range(xf.shape[0]):
        of[j] = pow_scalar(np.float64(xf[j]), a)


def power_of(x: np.ndarray, a: float, dtype: type = np.float64) -> np.ndarray:
    """A new array ``x ** a`` (:func:`power`) of ``dtype``, ``x``'s shape."""
    xs = np.ascontiguousarray(x)
    out = np.empty(xs.shape, dtype)
    power(xs, float(a), out)
    return out


@njit(cache=True, error_model="numpy")
def log_into(x, out):
    """``out[j] = log(x[j])`` (:func:`log_scalar`) for 1-D float64 arrays. O(n)."""
    for j in range(x.shape[0]):
        out[j] = log_scalar(x[j])
