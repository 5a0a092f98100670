"""A vectorisable float64 ``exp`` of non-positive arguments, for the DPP's kernel rows.

numba lowers ``np.exp`` in a loop to one libm call per element, which was a third of
greedy MAP's time, and a libm's result depends on the CPU's code path. This is
``samplers.ieee_math``'s exp (IEEE arithmetic and integer bit operations only), so
loops calling it vectorise and give the same bits on every CPU: within about 1 ulp of
libm on the range used.
"""

from __future__ import annotations

from numba import njit

from perdpp.samplers.ieee_math import EXP_LOW, exp_core


@njit(inline="always")
def exp_nonpositive_scalar(x):
    """``exp(x)`` for ``x <= 0`` (below -700 gives ~1e-304), branch-free so loops calling it vectorise."""
    return exp_core(max(x, EXP_LOW))


@njit(cache=True)
def exp_nonpositive(x, out):
    """``out[j] = exp(x[j])`` for ``x[j] <= 0`` (values below -700 give ~1e-304).

    ``x``, ``out``: float64 [K], contiguous; ``out`` may be ``x``. The array form
    of :func:`exp_nonpositive_scalar`. O(K), one pass, no allocation.
    """
    for j in range(x.shape[0]):
        out[j] = exp_nonpositive_scalar(x[j])
