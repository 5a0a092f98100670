"""The machine-independent float64 log, exp and pow: accuracy against ``math``, special values, fixed bits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from perdpp.samplers import ieee_math


@njit
def exp_all(x: np.ndarray) -> np.ndarray:  # pragma: no cover - numba
    """``exp_scalar`` of each element (it is inlined into callers, so it is tested from a kernel)."""
    out = np.empty_like(x)
    for j in range(x.shape[0]):
        out[j] = ieee_math.exp_scalar(x[j])
    return out


@njit
def pow_all(x: np.ndarray, a: np.ndarray) -> np.ndarray:  # pragma: no cover - numba
    """``pow_scalar(x[j], a[j])`` of each pair."""
    out = np.empty_like(x)
    for j in range(x.shape[0]):
        out[j] = ieee_math.pow_scalar(x[j], a[j])
    return out


def log_of(x: np.ndarray) -> np.ndarray:
    """``log_into`` into a new array."""
    out = np.empty_like(x)
    ieee_math.log_into(x, out)
    return out


def ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance in units in the last place, counting across zero (float64 bits mapped to an ordered integer)."""

    def ordered(v: np.ndarray) -> np.ndarray:
        bits = np.asarray(v, np.float64).view(np.int64)
        return np.where(bits < 0, np.int64(-(2**63)) - bits, bits)

    return np.abs(ordered(a) - ordered(b))


def positive_doubles(rng: np.random.Generator, n: int) -> np.ndarray:
    """Positive finite doubles uniform over bit patterns (subnormals to the largest), with 1.0 and values near it."""
    bits = rng.integers(1, 0x7FF0000000000000, n, dtype=np.int64).view(np.float64)
    near_one = 1.0 + rng.uniform(-0.3, 0.3, n // 4)
    return np.concatenate([bits, near_one, [1.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308]])


def test_log_within_one_ulp() -> None:
    """``log`` is within 1 ulp of ``math.log`` everywhere, and exact at powers of two."""
    x = positive_doubles(np.random.default_rng(1), 100_000)
    assert ulps(log_of(x), np.array([math.log(v) for v in x])).max() <= 1
    pow2 = np.ldexp(1.0, np.arange(-1074, 1024))
    assert ulps(log_of(pow2), np.array([math.log(v) for v in pow2])).max() == 0


def test_exp_within_one_ulp() -> None:
    """``exp`` is within 1 ulp of ``math.exp`` on its range, tiny arguments (subnormals) give 1, inputs are clamped."""
    rng = np.random.default_rng(2)
    pow2 = np.ldexp(1.0, np.arange(-1074, 10))
    x = np.concatenate(
        [rng.uniform(-700.0, 709.0, 100_000), rng.uniform(-1.0, 1.0, 20_000), pow2, -pow2, [0.0, 1.0, -700.0, 709.0]]
    )
    assert ulps(exp_all(x), np.array([math.exp(v) for v in x])).max() <= 1
    assert (exp_all(np.array([5e-324, -5e-324, 1e-300])) == 1.0).all()
    clamped = exp_all(np.array([-1e300, -745.0, -np.inf, 710.0, 1e300, np.inf]))
    np.testing.assert_array_equal(clamped, np.repeat(exp_all(np.array([-700.0, 709.0])), 3))
    assert np.isfinite(clamped).all() and (clamped >= 2.2250738585072014e-308).all()  # normal, never 0 or inf


def test_pow_relative_error() -> None:
    """``pow_scalar`` and ``power`` are within 2e-15 relative of ``math.pow`` for x in (1e-8, 1e4), |a| <= 1."""
    rng = np.random.default_rng(3)
    x = np.exp(rng.uniform(math.log(1e-8), math.log(1e4), 20_000))
    a = np.concatenate([rng.uniform(-1.0, 1.0, x.size - 4), [-1.0, 1.0, 0.5, -0.5]])
    ref = np.array([math.pow(v, e) for v, e in zip(x, a)])
    got = pow_all(x, a)
    assert (np.abs(got - ref) / ref).max() < 2e-15
    # power() holds one exponent for the whole array; it must be the same per-element function.
    for e in (-1.0, -0.4, 0.6, 1.0):
        np.testing.assert_array_equal(ieee_math.power_of(x, e), pow_all(x, np.full_like(x, e)))


def test_log_special_values() -> None:
    """``-inf`` at zero (either sign), NaN below zero and for NaN, ``inf`` at ``inf``."""
    out = log_of(np.array([0.0, -0.0, -1.0, -5e-324, -np.inf, np.nan, np.inf]))
    assert out[0] == -np.inf and out[1] == -np.inf
    assert np.isnan(out[2:6]).all()
    assert out[6] == np.inf
    assert log_of(np.array([1.0]))[0] == 0.0


def test_pow_special_values() -> None:
    """``0 ** a`` is 0 for a > 0, 1 for a == 0, inf for a < 0; ``x ** 0`` and ``1 ** a`` are exactly 1."""
    zeros = np.zeros(4)
    np.testing.assert_array_equal(pow_all(zeros, np.array([1e-300, 0.5, 1.0, 7.0])), zeros)
    assert pow_all(np.array([0.0]), np.array([0.0]))[0] == 1.0
    assert pow_all(np.array([0.0]), np.array([-0.5]))[0] == np.inf
    x = np.array([5e-324, 1e-300, 0.3, 1.0, 2.0, 1e300, 1.7976931348623157e308])
    np.testing.assert_array_equal(pow_all(x, np.zeros_like(x)), np.ones_like(x))
    np.testing.assert_array_equal(ieee_math.power_of(x, 0.0), np.ones_like(x))
    a = np.array([-1.0, -0.3, 0.7, 1.0, 3.5])
    np.testing.assert_array_equal(pow_all(np.ones_like(a), a), np.ones_like(a))
    np.testing.assert_array_equal(ieee_math.power_of(np.array([0.0, 0.0]), 0.6), [0.0, 0.0])


# Recorded outputs: any change of reduction, coefficients or evaluation order changes some of these bits.
LOG_BITS = [
    (1e-300, "-0x1.5963447f87fb5p+9"),
    (5e-324, "-0x1.74385446d71c3p+9"),
    (0.1, "-0x1.26bb1bbb55515p+1"),
    (0.5, "-0x1.62e42fefa39efp-1"),
    (1.0000000000000002, "0x1.fffffffffffffp-53"),
    (0.9999999, "-0x1.ad7f2b1049b9fp-24"),
    (2.0, "0x1.62e42fefa39efp-1"),
    (3.0, "0x1.193ea7aad030ap+0"),
    (10.0, "0x1.26bb1bbb55516p+1"),
    (1e10, "0x1.7069e2aa2aa5bp+4"),
    (1.7976931348623157e308, "0x1.62e42fefa39efp+9"),
    (math.pi, "0x1.250d048e7a1bdp+0"),
]
EXP_BITS = [
    (-700.0, "0x1.14f2b0fb9307fp-1010"),
    (-745.0, "0x1.14f2b0fb9307fp-1010"),
    (-1.0, "0x1.78b56362cef38p-2"),
    (-1e-300, "0x1.0000000000000p+0"),
    (0.0, "0x1.0000000000000p+0"),
    (0.5, "0x1.a61298e1e069cp+0"),
    (1.0, "0x1.5bf0a8b14576ap+1"),
    (2.0**-30, "0x1.0000000400000p+0"),
    (10.0, "0x1.5829dcf950560p+14"),
    (88.7, "0x1.f4705bbffae5cp+127"),
    (709.0, "0x1.d422d2be5dc9bp+1022"),
    (1000.0, "0x1.d422d2be5dc9bp+1022"),
]
POW_BITS = [
    (0.5, 0.6, "0x1.51cb453b9536cp-1"),
    (1e-8, -1.0, "0x1.7d7840000000cp+26"),
    (1e4, 1.0, "0x1.3880000000005p+13"),
    (2.0, 0.5, "0x1.6a09e667f3bccp+0"),
    (3.0, -0.4, "0x1.49ee032821818p-1"),
    (0.123, 0.7, "0x1.d8597dd87078cp-3"),
    (7.0, 1.0, "0x1.bffffffffffffp+2"),
    (1e-3, 0.25, "0x1.6c310e3769f3fp-3"),
    (1.0, 0.9, "0x1.0000000000000p+0"),
    (50.0, -0.6, "0x1.87b8d3f012dd4p-4"),
    (0.999, 0.4, "0x1.ffcb8e32d228dp-1"),
    (123.456, 0.333, "0x1.3e2a73e3fb007p+2"),
]


def hexes(v: np.ndarray) -> list[str]:
    """Each element's exact ``float.hex``."""
    return [float(e).hex() for e in v]


def test_recorded_bits() -> None:
    """``log_into``, ``exp_scalar``, ``pow_scalar`` and ``power`` reproduce the recorded outputs exactly."""
    assert hexes(log_of(np.array([x for x, _ in LOG_BITS]))) == [h for _, h in LOG_BITS]
    assert hexes(exp_all(np.array([x for x, _ in EXP_BITS]))) == [h for _, h in EXP_BITS]
    x, a = np.array([r[0] for r in POW_BITS]), np.array([r[1] for r in POW_BITS])
    assert hexes(pow_all(x, a)) == [r[2] for r in POW_BITS]
    assert [float(ieee_math.power_of(np.array([xi]), ai)[0]).hex() for xi, ai in zip(x, a)] == [r[2] for r in POW_BITS]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_power_of_keeps_dtype(dtype: type) -> None:
    """The output has the asked dtype and ``x``'s shape, each element the float64 result rounded once to it."""
    x = np.random.default_rng(4).uniform(0.0, 3.0, (3, 5)).astype(np.float32)
    out = ieee_math.power_of(x, 0.6, dtype)
    assert out.dtype == dtype and out.shape == x.shape
    exact = pow_all(x.astype(np.float64).ravel(), np.full(x.size, 0.6)).reshape(x.shape)
    np.testing.assert_array_equal(out.view(np.uint8), exact.astype(dtype).view(np.uint8))
    # A non-contiguous input is read in its own element order.
    np.testing.assert_array_equal(ieee_math.power_of(x.T, 0.6, dtype), out.T)
