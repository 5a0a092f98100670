"""The Q-networks' arithmetic: forward pass, backward pass and Adam as fixed-order numba kernels.

Why our own kernels. A training run must give the same numbers on every x86-64 CPU,
whatever its vector unit (SSE, AVX2, AVX-512, AMX), its BLAS branch or its thread count.
A BLAS (MKL, OpenBLAS) or ATen picks a kernel per CPU, and each kernel sums a dot product
in its own order (blocked by its vector width, split across threads, with or without
fused multiply-adds), so the last bit of a product, and from there a whole training run,
depends on the machine. These kernels define the order instead:

- Every output is one chain of IEEE float32 operations in a fixed order (below). An IEEE
  add, multiply, divide or square root rounds the same on every CPU; numba compiles
  without ``fastmath``, so LLVM neither reassociates a sum nor fuses a multiply and an add
  into an FMA (which would round once instead of twice).
- Loops are vectorised across *independent* outputs (the units of a layer, the elements
  of a parameter row), never by splitting one sum: a vector lane computes exactly what
  the scalar code would, so SSE, AVX2 and AVX-512 builds of a kernel give the same bits.
- Nothing is threaded; a row of an output depends only on its own input row and the
  weights, never on how many rows the call has (so a pass over some rows of a batch
  gives exactly those rows of the full pass: the learner's candidate cache relies on it).

The order, per seed (a network is a flat float32 row in ``agents.qnet``'s layout; layer l
has weights ``W [fan_in, fan_out]`` row-major and bias ``b [fan_out]``):

- forward: ``z_j = b_j``, then ``z_j = z_j + x_k * W_kj`` for k = 0, 1, ... (each product
  rounded, then the sum); hidden layers ``h_j = +0 if z_j <= 0 else z_j`` (a NaN stays
  NaN). Terms are not skipped, so a NaN or inf input propagates.
- backward, from ``g = dLoss/dz [B, fan_out]``: ``db_j = sum_i g_ij`` over the batch rows
  i = 0, 1, ...; ``dW_kj = sum_i h_ik * g_ij`` over i in order; the layer's input gradient
  ``gh_ik = sum_j g_ij * W_kj`` over j in order, then ``gh_ik = 0`` unless ``h_ik > 0``
  (the ReLU mask of the layer below). Every sum starts from ``+0``, and terms with a
  zero factor are left out: ``h_ik == 0`` in ``dW`` where fan-out >= fan-in, else
  ``g_ij == 0``; ``g_ij == 0`` in ``gh``. That changes no finite sum (a sum that starts
  at ``+0`` is never ``-0``, and adding ``+-0`` leaves it as it is); only an infinite or
  NaN gradient, a diverged run, could see which terms were left out. It is what makes
  the pass cheap: half a ReLU layer's activations are zero, and the output layer's
  gradient has one nonzero entry per row (the taken action).
- Adam (Kingma and Ba, with bias correction, as ``torch.optim.Adam``): per element
  ``m = b1 m + (1 - b1) g``, ``v = b2 v + (1 - b2) (g g)``,
  ``p = p - a (m / (sqrt(v) / c2 + eps))`` in float32, with ``a = lr / (1 - b1^t)`` and
  ``c2 = sqrt(1 - b2^t)`` computed in float64 from powers kept by repeated multiplication
  (no ``pow``: a libm's ``pow`` has per-CPU code paths) and rounded once to float32.

``agents.qnet`` is the same network in torch (``baddbmm``; autograd checks its backward
pass); the tests hold these kernels to it within float32 rounding, and to plain Python
loops of the order above bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit


def layout_of(shapes: Sequence[tuple[int, int]]) -> np.ndarray:
    """int64 ``[L, 4]``: (weight offset, bias offset, fan-in, fan-out) of each layer of an ``agents.qnet.param_shapes``
    list (``[W1, b1, ..., W_L, b_L]``, ``W_l`` of shape ``(in, out)``, ``b_l`` of shape ``(1, out)``)."""
    rows, off = [], 0
    for i in range(0, len(shapes), 2):
        fan_in, fan_out = shapes[i]
        rows.append((off, off + fan_in * fan_out, fan_in, fan_out))
        off += fan_in * fan_out + fan_out
    return np.array(rows, np.int64)


@njit(inline="always")
def _dense_rows(p, w_off, bias, x0, x1, x2, x3, y0, y1, y2, y3, fan_in, fan_out):  # pragma: no cover - numba
    """Four rows of one layer at once (``y_r = b + sum_k x_r[k] W[k]`` in k order, row by row the same
    operations as alone): each weight row is loaded once for the four, and the four independent
    chains hide the latency of the additions."""
    for j in range(fan_out):
        b = bias[j]
        y0[j] = b
        y1[j] = b
        y2[j] = b
        y3[j] = b
    for k in range(fan_in):
        a0 = x0[k]
        a1 = x1[k]
        a2 = x2[k]
        a3 = x3[k]
        w = p[w_off + k * fan_out : w_off + (k + 1) * fan_out]
        for j in range(fan_out):
            wj = w[j]
            y0[j] = y0[j] + a0 * wj
            y1[j] = y1[j] + a1 * wj
            y2[j] = y2[j] + a2 * wj
            y3[j] = y3[j] + a3 * wj


@njit(cache=True, nogil=True)
def _forward_kernel(flat, layout, bufs):  # pragma: no cover - numba
    """``bufs[l + 1] = layer_l(bufs[l])`` for every layer: bufs[0] the input [S, N, in], bufs[-1] the Q-values.

    flat float32 [S, n] (C order); bufs a tuple of C-ordered float32 [S, N, width] arrays.
    O(S N sum_l in_l out_l); the order of the module docstring. Rows go four at a time,
    the last one to three alone: each row's numbers are its own either way.
    """
    n_layers = layout.shape[0]
    n_seeds = flat.shape[0]
    zero = np.float32(0.0)
    for layer in range(n_layers):
        w_off, b_off, fan_in, fan_out = layout[layer, 0], layout[layer, 1], layout[layer, 2], layout[layer, 3]
        src = bufs[layer]
        dst = bufs[layer + 1]
        n_rows = src.shape[1]
        for s in range(n_seeds):
            p = flat[s]
            bias = p[b_off : b_off + fan_out]
            full = n_rows - n_rows % 4
            for i in range(0, full, 4):
                _dense_rows(
                    p,
                    w_off,
                    bias,
                    src[s, i],
                    src[s, i + 1],
                    src[s, i + 2],
                    src[s, i + 3],
                    dst[s, i],
                    dst[s, i + 1],
                    dst[s, i + 2],
                    dst[s, i + 3],
                    fan_in,
                    fan_out,
                )
            for i in range(full, n_rows):
                x = src[s, i]
                y = dst[s, i]
                for j in range(fan_out):
                    y[j] = bias[j]
                for k in range(fan_in):
                    xk = x[k]
                    w = p[w_off + k * fan_out : w_off + (k + 1) * fan_out]
                    for j in range(fan_out):
                        y[j] = y[j] + xk * w[j]
            if layer < n_layers - 1:
                for i in range(n_rows):
                    y = dst[s, i]
                    for j in range(fan_out):
                        v = y[j]
                        y[j] = zero if v <= zero else v


@njit(inline="always")
def _nonzero(v, out):  # pragma: no cover - numba
    """The positions of the nonzero entries of ``v`` into ``out``, in order; their count (no branch to mispredict)."""
    n = 0
    for k in range(v.shape[0]):
        out[n] = k
        n += v[k] != 0
    return n


@njit(cache=True, nogil=True)
def _backward_kernel(flat, layout, acts, grad_out, grad, scratch):  # pragma: no cover - numba
    """Every parameter's gradient into ``grad`` [S, n] (the parameters' layout) from ``grad_out`` = dLoss/dQ [S, B, A].

    acts: the forward pass's inputs of each layer (acts[0] the observations), C-ordered
    float32 [S, B, in_l]; scratch: float32 [2, B * max width + max in * out] (the
    gradient flowing down, and the transposed weights or weight gradient). O(S B sum_l in_l out_l) at most.

    A layer's weight gradient is summed over the batch rows in order either way round:
    by weight rows (vectorised over the fan-out) where the fan-out is at least the
    fan-in, else by weight columns into a transposed buffer (vectorised over the fan-in:
    the output layer, whose gradient has one nonzero entry per row).
    """
    n_layers = layout.shape[0]
    n_seeds, batch = grad_out.shape[0], grad_out.shape[1]
    zero = np.float32(0.0)
    nz = np.empty(scratch.shape[1], np.int64)
    for s in range(n_seeds):
        p = flat[s]
        gr = grad[s]
        g = grad_out[s].reshape(grad_out.shape[1] * grad_out.shape[2])  # dLoss/dz of the current layer, [B * out]
        buf = 0
        for layer in range(n_layers - 1, -1, -1):
            w_off, b_off, fan_in, fan_out = layout[layer, 0], layout[layer, 1], layout[layer, 2], layout[layer, 3]
            h = acts[layer][s]
            area = scratch[buf]
            dw = gr[w_off : w_off + fan_in * fan_out]
            db = gr[b_off : b_off + fan_out]
            for j in range(fan_out):
                db[j] = zero
            for i in range(batch):
                gi = g[i * fan_out : (i + 1) * fan_out]
                for j in range(fan_out):
                    db[j] = db[j] + gi[j]
            if fan_out >= fan_in:
                for j in range(fan_in * fan_out):
                    dw[j] = zero
                for i in range(batch):
                    gi = g[i * fan_out : (i + 1) * fan_out]
                    hi = h[i]
                    n_nz = _nonzero(hi, nz)
                    t = 0
                    while t + 4 <= n_nz:  # four weight rows per pass over g's row (four different outputs)
                        k0, k1, k2, k3 = nz[t], nz[t + 1], nz[t + 2], nz[t + 3]
                        h0, h1, h2, h3 = hi[k0], hi[k1], hi[k2], hi[k3]
                        d0 = dw[k0 * fan_out : (k0 + 1) * fan_out]
                        d1 = dw[k1 * fan_out : (k1 + 1) * fan_out]
                        d2 = dw[k2 * fan_out : (k2 + 1) * fan_out]
                        d3 = dw[k3 * fan_out : (k3 + 1) * fan_out]
                        for j in range(fan_out):
                            gj = gi[j]
                            d0[j] = d0[j] + h0 * gj
                            d1[j] = d1[j] + h1 * gj
                            d2[j] = d2[j] + h2 * gj
                            d3[j] = d3[j] + h3 * gj
                        t += 4
                    for u in range(t, n_nz):
                        k = nz[u]
                        hv = hi[k]
                        d = dw[k * fan_out : (k + 1) * fan_out]
                        for j in range(fan_out):
                            d[j] = d[j] + hv * gi[j]
            else:
                dwt = area[batch * fan_in : batch * fan_in + fan_out * fan_in]  # [out, in]
                for j in range(fan_in * fan_out):
                    dwt[j] = zero
                for i in range(batch):
                    hi = h[i]
                    gi = g[i * fan_out : (i + 1) * fan_out]
                    n_nz = _nonzero(gi, nz)
                    for t in range(n_nz):
                        j = nz[t]
                        gv = gi[j]
                        d = dwt[j * fan_in : (j + 1) * fan_in]
                        for k in range(fan_in):
                            d[k] = d[k] + gv * hi[k]
                for k in range(fan_in):
                    row = dw[k * fan_out : (k + 1) * fan_out]
                    for j in range(fan_out):
                        row[j] = dwt[j * fan_in + k]
            if layer == 0:
                break
            # The gradient of the layer's input, through the ReLU of the layer below.
            wt = area[batch * fan_in : batch * fan_in + fan_out * fan_in]  # W transposed: [out, in]
            for k in range(fan_in):
                row = p[w_off + k * fan_out : w_off + (k + 1) * fan_out]
                for j in range(fan_out):
                    wt[j * fan_in + k] = row[j]
            down = area[: batch * fan_in]
            for i in range(batch):
                r = down[i * fan_in : (i + 1) * fan_in]
                for k in range(fan_in):
                    r[k] = zero
                gi = g[i * fan_out : (i + 1) * fan_out]
                n_nz = _nonzero(gi, nz)
                t = 0
                while t + 4 <= n_nz:  # four terms per pass over the row, added one after another as alone
                    j0, j1, j2, j3 = nz[t], nz[t + 1], nz[t + 2], nz[t + 3]
                    g0, g1, g2, g3 = gi[j0], gi[j1], gi[j2], gi[j3]
                    c0 = wt[j0 * fan_in : (j0 + 1) * fan_in]
                    c1 = wt[j1 * fan_in : (j1 + 1) * fan_in]
                    c2 = wt[j2 * fan_in : (j2 + 1) * fan_in]
                    c3 = wt[j3 * fan_in : (j3 + 1) * fan_in]
                    for k in range(fan_in):
                        v = r[k] + g0 * c0[k]
                        v = v + g1 * c1[k]
                        v = v + g2 * c2[k]
                        r[k] = v + g3 * c3[k]
                    t += 4
                for u in range(t, n_nz):
                    j = nz[u]
                    gv = gi[j]
                    col = wt[j * fan_in : (j + 1) * fan_in]
                    for k in range(fan_in):
                        r[k] = r[k] + gv * col[k]
                hi = h[i]
                for k in range(fan_in):
                    r[k] = r[k] if hi[k] > zero else zero
            g = down
            buf = 1 - buf


# error_model="numpy": a float division by zero gives inf/NaN as IEEE says, with no check that would keep
# the loop from vectorising.
@njit(cache=True, nogil=True, error_model="numpy")
def _adam_kernel(p, g, m, v, b1, b2, one_minus_b1, one_minus_b2, step, c2, eps):  # pragma: no cover - numba
    """One Adam step over flat float32 rows (any equal 2-D shapes), the update of the module docstring. O(size)."""
    for s in range(p.shape[0]):
        pr, gr, mr, vr = p[s], g[s], m[s], v[s]
        for j in range(pr.shape[0]):
            gj = gr[j]
            mj = b1 * mr[j] + one_minus_b1 * gj
            vj = b2 * vr[j] + one_minus_b2 * (gj * gj)
            mr[j] = mj
            vr[j] = vj
            pr[j] = pr[j] - step * (mj / (np.sqrt(vj) / c2 + eps))


class Mlp:
    """Forward and backward passes of one network shape over flat parameter rows ``[S, n]`` (``agents.qnet`` layout)."""

    def __init__(self, shapes: Sequence[tuple[int, int]]) -> None:
        self.layout = layout_of(shapes)
        self.widths = [int(shapes[0][0])] + [int(c) for c in self.layout[:, 3]]
        self._max_weights = max(int(i) * int(o) for _, _, i, o in self.layout)  # the largest layer's W (transposed)
        self._scratch = np.zeros((2, 0), np.float32)

    def forward(self, flat: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """Q-values ``[S, N, A]`` of the nets in ``flat`` [S, n] on ``x`` [S, N, in], and each layer's input
        (``acts[0]`` is ``x``, ``acts[-1]`` the penultimate features); new arrays but ``x``."""
        x = np.ascontiguousarray(x, np.float32)
        s, n = x.shape[0], x.shape[1]
        bufs = [x] + [np.empty((s, n, w), np.float32) for w in self.widths[1:]]
        _forward_kernel(flat, self.layout, tuple(bufs))
        return bufs[-1], bufs[:-1]

    def backward(self, flat: np.ndarray, acts: Sequence[np.ndarray], grad_out: np.ndarray, grad: np.ndarray) -> None:
        """The gradients of every parameter into ``grad`` [S, n] from ``grad_out`` = dLoss/dQ ``[S, B, A]``."""
        batch = grad_out.shape[1]
        need = batch * max(self.widths) + self._max_weights
        if self._scratch.shape[1] < need:
            self._scratch = np.zeros((2, need), np.float32)
        _backward_kernel(
            flat,
            self.layout,
            tuple(np.ascontiguousarray(a, np.float32) for a in acts),
            np.ascontiguousarray(grad_out, np.float32),
            grad,
            self._scratch,
        )


class Adam:
    """Adam on a flat float32 parameter buffer ``[S, n]``: elementwise, so row s is seed s's own optimiser."""

    def __init__(
        self, flat: np.ndarray, lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8
    ) -> None:
        self.flat = flat
        self.lr, self.b1, self.b2, self.eps = float(lr), float(betas[0]), float(betas[1]), float(eps)
        self.m = np.zeros_like(flat)
        self.v = np.zeros_like(flat)
        self.t = 0
        self._b1_t = 1.0  # b1 ** t and b2 ** t, by repeated float64 multiplication
        self._b2_t = 1.0

    def step(self, grad: np.ndarray) -> None:
        """Apply one update with ``grad`` (the buffer's shape)."""
        self.t += 1
        self._b1_t *= self.b1
        self._b2_t *= self.b2
        f = np.float32
        _adam_kernel(
            self.flat,
            grad,
            self.m,
            self.v,
            f(self.b1),
            f(self.b2),
            f(1.0 - self.b1),
            f(1.0 - self.b2),
            f(self.lr / (1.0 - self._b1_t)),
            f(np.sqrt(1.0 - self._b2_t)),
            f(self.eps),
        )

    def state(self) -> dict[str, object]:
        """What resumes the optimiser: the moments, the step count and the kept powers."""
        return {"m": self.m.copy(), "v": self.v.copy(), "t": self.t, "b1_t": self._b1_t, "b2_t": self._b2_t}


def flatten(params: Sequence[object]) -> np.ndarray:
    """Per-layer parameters ``[W1, b1, ...]`` (tensors or arrays ``[S, r, c]``) as one float32 ``[S, n]`` array."""
    arrays = [np.asarray(p.numpy() if hasattr(p, "numpy") else p, np.float32) for p in params]
    s = arrays[0].shape[0]
    return np.ascontiguousarray(np.concatenate([a.reshape(s, -1) for a in arrays], axis=1))


def forward_params(params: Sequence[object], x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """:meth:`Mlp.forward` of networks given per layer (``[W1, b1, ...]``, ``[S, r, c]`` each) on ``x [S, N, in]``."""
    shapes = [(int(p.shape[1]), int(p.shape[2])) for p in params]
    return Mlp(shapes).forward(flatten(params), x)
