"""The Q-networks' forward and backward passes as the MKL calls torch's CPU build makes for them.

``agents.qnet`` runs a layer as ``torch.baddbmm`` and its backward as two ``torch.bmm``, a
ReLU mask and a column sum. For float32 CPU tensors with ``contraction * rows * cols >=
400`` (smaller products take torch's own loop), torch computes each product with one
MKL call on the column-major view of the row-major matrices: ``sgemm`` for one seed,
``sgemm_batch`` (one group of S) for several; a ``baddbmm`` first copies the broadcast
bias into its output and calls with ``beta = 1``. The rest is elementwise (ReLU, the ReLU
mask) or a column sum in a fixed order (``agents.torch_sum``). This module makes the
same MKL calls, with the same pointers, leading dimensions and flags, from one numba
function per pass, so a pass costs one dispatch instead of one per torch op and gives
the same float32 values bit for bit.

MKL's result depends on where its output lies (an output 4 bytes off a 16-byte
boundary rounds differently), so every product is written to a 64-byte aligned buffer,
as torch's allocations are. Inputs are the caller's own arrays, as torch gets them.

A network is a flat parameter buffer ``[S, n]`` (``agents.qnet`` layout) and a
``layout`` int64 ``[L, 4]`` of (weight offset, bias offset, fan-in, fan-out) per layer.
:func:`available` says whether torch's library exports the MKL symbols;
``agents.learner`` compares the first call of every shape with ``agents.qnet`` and keeps
qnet for the run if any value differs.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import torch
from numba import njit, types

from perdpp.agents.torch_sum import _LEVELS, _column_sums, vector_lanes, wide_columns

_LIB = os.path.join(os.path.dirname(torch.__file__), "lib", "libtorch_cpu.so")
#: Below this contraction * rows * cols torch multiplies with its own loop, not MKL.
MKL_MIN_PRODUCT = 400
_N, _T = 78, 84  # 'N', 'T'


def _load() -> bool:
    """Make MKL's Fortran ``SGEMM``/``SGEMM_BATCH`` from torch's library visible to numba's linker."""
    try:
        import ctypes

        import llvmlite.binding as llvm

        lib = ctypes.CDLL(_LIB)
        if not (hasattr(lib, "SGEMM") and hasattr(lib, "SGEMM_BATCH")):
            return False
        llvm.load_library_permanently(_LIB)
        return "mkl" in torch.__config__.show().lower()
    except (OSError, AttributeError, RuntimeError):
        return False


_AVAILABLE = _load()


def available() -> bool:
    """Whether this torch build exports MKL's sgemm (then this module can run)."""
    return _AVAILABLE


# Every argument is passed by address (Fortran interface); addresses as pointer-sized integers.
_P = types.intp
_sgemm = types.ExternalFunction("SGEMM", types.void(*([_P] * 13)))
_sgemm_batch = types.ExternalFunction("SGEMM_BATCH", types.void(*([_P] * 15)))


@njit(cache=True)
def _aligned(count):  # pragma: no cover - numba
    """A float32 [count] array whose first element is on a 64-byte boundary."""
    raw = np.empty(count + 16, np.float32)
    start = ((-raw.ctypes.data) & 63) >> 2
    return raw[start:start + count]


@njit(cache=True)
def _gemm(ta, tb, m, n, k, a, a_off, sa, lda, b, sb, ldb, beta, c, sc, ldc, batch, iv, fv, cv, pv):  # pragma: no cover
    """Column-major ``C = op(A) op(B) + beta C`` for ``batch`` matrices at byte strides ``sa``, ``sb``, ``sc``.

    ``a``, ``b``, ``c``: the float32 arrays holding the matrices (the first of ``a`` at byte
    offset ``a_off``, of ``b`` and ``c`` at their start); they are arguments, so they stay
    alive for the call. One matrix: ``SGEMM``; more: ``SGEMM_BATCH`` with one group.
    ``iv`` int32 [8], ``fv`` float32 [2], ``cv`` uint8 [2], ``pv`` int64 [3, >= batch] scratch.
    """
    iv[0] = m
    iv[1] = n
    iv[2] = k
    iv[3] = lda
    iv[4] = ldb
    iv[5] = ldc
    iv[6] = 1
    iv[7] = batch
    fv[0] = 1.0
    fv[1] = beta
    cv[0] = ta
    cv[1] = tb
    ip = iv.ctypes.data
    fp = fv.ctypes.data
    cp = cv.ctypes.data
    pa = a.ctypes.data + a_off
    pb = b.ctypes.data
    pc = c.ctypes.data
    if batch == 1:
        _sgemm(cp, cp + 1, ip, ip + 4, ip + 8, fp, pa, ip + 12, pb, ip + 16, fp + 4, pc, ip + 20)
        return
    for q in range(batch):
        pv[0, q] = pa + q * sa
        pv[1, q] = pb + q * sb
        pv[2, q] = pc + q * sc
    _sgemm_batch(cp, cp + 1, ip, ip + 4, ip + 8, fp, pv[0].ctypes.data, ip + 12, pv[1].ctypes.data, ip + 16,
                 fp + 4, pv[2].ctypes.data, ip + 20, ip + 24, ip + 28)


@njit(cache=True)
def forward_kernel(flat, layout, x, iv, fv, cv, pv):  # pragma: no cover - numba
    """Outputs of every layer for inputs ``x`` float32 [S, N, in] (C order): one aligned float32 buffer.

    ``flat`` float32 [S, n] (rows may be strided), ``layout`` as the module docstring.
    Layer l's output ``[S, N, out_l]`` starts at a 64-byte boundary of the returned buffer
    (the offsets follow from the layout). Per layer: the bias copied into the product's
    buffer, then MKL with ``beta = 1`` (``torch.baddbmm``); all but the last layer then
    through the ReLU as ``torch.relu_`` (NaN and -0.0 kept).
    """
    s, n, _ = x.shape
    n_layers = layout.shape[0]
    total = 0
    for layer in range(n_layers):
        total += (s * n * layout[layer, 3] + 15) & ~15
    out = _aligned(total)
    seed_bytes = flat.strides[0]
    widest = 0
    for layer in range(n_layers - 1):
        widest = max(widest, layout[layer, 3])
    z = _aligned(s * n * widest)  # a hidden layer's product before the ReLU
    src = x.reshape(x.size)
    src_seed = x.strides[0]
    start = 0
    zero = np.float32(0.0)
    for layer in range(n_layers):
        w_off, b_off, fan_in, fan_out = layout[layer, 0], layout[layer, 1], layout[layer, 2], layout[layer, 3]
        size = s * n * fan_out
        y = out[start:start + size]
        last = layer == n_layers - 1
        dst = y if last else z[:size]
        for q in range(s):  # 1-D slices: contiguous loops the compiler vectorises
            bias = flat[q, b_off:b_off + fan_out]
            for r in range(n):
                row = dst[(q * n + r) * fan_out:(q * n + r + 1) * fan_out]
                for c in range(fan_out):
                    row[c] = bias[c]
        _gemm(_N, _N, fan_out, n, fan_in, flat, 4 * w_off, seed_bytes, fan_out, src, src_seed, fan_in, 1.0,
              dst, 4 * n * fan_out, fan_out, s, iv, fv, cv, pv)
        if not last:
            # Out of place: an in-place conditional store compiles to masked stores, slow on some CPUs.
            for j in range(size):
                v = dst[j]
                y[j] = zero if v < zero else v
        src = y
        src_seed = 4 * n * fan_out
        start += (size + 15) & ~15
    return out


@njit(cache=True)
def backward_kernel(flat, layout, acts, grad_out, wides, grad, iv, fv, cv, pv):  # pragma: no cover - numba
    """Every parameter's gradient, written into ``grad`` float32 [S, n] (the parameters' layout), unclipped.

    ``acts``: tuple of the layers' inputs ``[S, N, in_l]`` (float32, C order per seed:
    ``x``, then the post-ReLU outputs); ``grad_out`` float32 [S, N, out_L] (C order).
    Per layer, from the last: ``dW = h^T g`` (MKL, as ``torch.bmm(h.transpose(1, 2), g)``),
    ``db`` = g summed over the rows in torch's order (``agents.torch_sum``), then
    ``g <- (g W^T)`` masked where the layer's input ``h <= 0`` (``torch.bmm`` then
    ``threshold_backward``). ``wides`` int64 [L]: ``torch_sum.wide_columns`` of each fan-out.
    """
    s, n, _ = grad_out.shape
    n_layers = layout.shape[0]
    seed_bytes = flat.strides[0]
    cols = 1
    for layer in range(n_layers):
        cols = max(cols, layout[layer, 3])
    acc = np.empty((_LEVELS, cols), np.float32)
    parts = np.empty((4, cols), np.float32)
    sums = np.empty((s, 1, cols), np.float32)
    g3 = grad_out
    for layer in range(n_layers - 1, -1, -1):
        w_off, b_off, fan_in, fan_out = layout[layer, 0], layout[layer, 1], layout[layer, 2], layout[layer, 3]
        h = acts[layer]
        g_seed = g3.strides[0]
        dw = _aligned(s * fan_in * fan_out)
        _gemm(_N, _T, fan_out, fan_in, n, g3, 0, g_seed, fan_out, h, h.strides[0], fan_in, 0.0,
              dw, 4 * fan_in * fan_out, fan_out, s, iv, fv, cv, pv)
        block = fan_in * fan_out
        for q in range(s):
            dst = grad[q, w_off:w_off + block]
            src_w = dw[q * block:(q + 1) * block]
            for j in range(block):
                dst[j] = src_w[j]
        _column_sums(g3, wides[layer], sums[:, :, :fan_out], acc, parts)
        for q in range(s):
            dst = grad[q, b_off:b_off + fan_out]
            for c in range(fan_out):
                dst[c] = sums[q, 0, c]
        if layer > 0:
            raw = _aligned(s * n * fan_in)
            _gemm(_T, _N, fan_in, n, fan_out, flat, 4 * w_off, seed_bytes, fan_out, g3, g_seed, fan_out, 0.0,
                  raw, 4 * n * fan_in, fan_in, s, iv, fv, cv, pv)
            gh = _aligned(s * n * fan_in)  # out of place, as in the forward pass
            hf = h.reshape(h.size)
            zero = np.float32(0.0)
            for j in range(s * n * fan_in):
                gh[j] = zero if hf[j] <= zero else raw[j]
            g3 = gh.reshape((s, n, fan_in))


def layout_of(shapes: Sequence[tuple[int, int]]) -> np.ndarray:
    """``layout`` int64 [L, 4] of an ``agents.qnet.param_shapes`` list."""
    rows, off = [], 0
    for i in range(0, len(shapes), 2):
        fan_in, fan_out = shapes[i]
        rows.append((off, off + fan_in * fan_out, fan_in, fan_out))
        off += fan_in * fan_out + fan_out
    return np.array(rows, np.int64)


class MklMlp:
    """Forward and backward passes of one network shape (``agents.qnet`` layout) through MKL directly."""

    def __init__(self, shapes: Sequence[tuple[int, int]], max_batch: int) -> None:
        self.layout = layout_of(shapes)
        self._sizes = [int(r) for r in self.layout[:, 3]]
        self._wides = np.array([wide_columns(c, vector_lanes()) for c in self._sizes], np.int64)
        self._iv = np.zeros(8, np.int32)
        self._fv = np.zeros(2, np.float32)
        self._cv = np.zeros(2, np.uint8)
        self._pv = np.zeros((3, max(1, max_batch)), np.int64)
        self._handles: dict[int, bool] = {}

    def handles(self, rows: int) -> bool:
        """Whether every product of a pass over ``rows`` rows per seed goes to MKL in torch (else torch's own loop)."""
        ok = self._handles.get(rows)
        if ok is None:
            ok = (all(rows * int(i) * int(o) >= MKL_MIN_PRODUCT for _, _, i, o in self.layout)
                  and min(self._sizes) > 1)
            self._handles[rows] = ok
        return ok

    def forward(self, flat: np.ndarray, x: np.ndarray) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """``agents.qnet.forward`` of the nets in ``flat`` [S, n] on ``x`` [S, N, in]: Q [S, N, A], activations."""
        s, n = x.shape[0], x.shape[1]
        if s > self._pv.shape[1]:
            self._pv = np.zeros((3, s), np.int64)
        out = forward_kernel(flat, self.layout, x, self._iv, self._fv, self._cv, self._pv)
        acts = [torch.from_numpy(x)]
        start = 0
        for i, c in enumerate(self._sizes):
            size = s * n * c
            t = torch.from_numpy(out[start:start + size].reshape(s, n, c))
            if i == len(self._sizes) - 1:
                return t, acts
            acts.append(t)
            start += (size + 15) & ~15
        raise AssertionError("unreachable")  # pragma: no cover

    def backward(self, flat: np.ndarray, acts: Sequence[np.ndarray], grad_out: np.ndarray, grad: np.ndarray) -> None:
        """``agents.qnet.backward``'s gradients, written into ``grad`` [S, n] in the parameters' layout."""
        if grad_out.shape[0] > self._pv.shape[1]:
            self._pv = np.zeros((3, grad_out.shape[0]), np.int64)
        backward_kernel(flat, self.layout, tuple(acts), grad_out, self._wides, grad, self._iv, self._fv, self._cv,
                        self._pv)
