"""MinAtar's Q-network (Young and Tian 2019) as fixed-order numba kernels: the forward and the backward pass.

The network: an ``H x W x C`` image, one 3x3 convolution to ``F`` channels (stride 1, no
padding: ``OH x OW = (H - 2) x (W - 2)`` positions), ReLU, flattened, a dense layer to
``hidden`` units, ReLU, a dense layer to one Q-value per action. MinAtar has ``10 x 10 x C``
boolean observations, ``F = 16`` and ``hidden = 128``; the kernels take any float32 input.

The rules are ``agents.mlp``'s (its docstring says why): every output is one chain of IEEE
float32 operations in the fixed order below; numba compiles without ``fastmath``, so no sum
is reassociated and no multiply and add are fused; loops are vectorised across independent
outputs only (a lane computes what the scalar code would); nothing is threaded; a row's
values depend only on its own input row and the weights, never on how many rows the call
has or which seeds share the group.

Layouts (seed s's network is the flat float32 row ``flat[s]`` of ``param_count`` values):

- an observation row is the ``(H, W, C)`` array in C order: ``x [S, N, H * W * C]``;
- the flat row holds, in order, ``Wc [9C, F]`` with row ``t = (ky * 3 + kx) * C + c`` (so
  ``[ky, kx, c, f]``: a patch of the image read in ``(ky, kx, c)`` order times ``Wc`` is the
  convolution at one position), ``bc [F]``, ``W1 [OH * OW * F, hidden]``, ``b1``, ``W2 [hidden, A]``,
  ``b2``; every matrix ``[fan_in, fan_out]`` row-major, as in ``agents.qnet`` (``param_shapes``
  gives the shapes, and ``qnet.views`` the per-layer views);
- the convolution's output is flattened position by position, ``k = (y * OW + x) * F + f``
  (``(y, x, f)`` row-major, channel last like the input).

``to_torch`` and ``from_torch`` map this to PyTorch's ``Conv2d`` and ``Linear`` parameters
(NCHW images, ``Flatten`` of ``[F, OH, OW]``); ``init_flat`` draws PyTorch's default
distribution, seed by seed, as ``agents.qnet.init_flat`` draws it (the same on every CPU).

The order. "From b" means a sum starts at ``b`` and adds its terms one by one in the order
given, each product rounded, then the sum:

- ``z0[y, x, f]`` from ``bc[f]``, terms ``x[y + ky, x + kx, c] * Wc[t, f]`` for t = 0, 1, ...
  (``(ky, kx, c)`` lexicographic); ``h0 = +0 if z0 <= 0 else z0`` (a NaN stays NaN);
- ``z1[j]`` from ``b1[j]``, terms ``h0[k] * W1[k, j]`` for k = 0, 1, ...; ``h1`` its ReLU;
- ``q[a]`` from ``b2[a]``, terms ``h1[k] * W2[k, a]`` for k = 0, 1, ...;
- backward, from ``g2 = dLoss/dq [B, A]`` and batch rows i = 0, 1, ...: ``db2[a]`` from +0,
  terms ``g2[i, a]`` over i; ``dW2[k, a]`` from +0, terms ``h1[i, k] * g2[i, a]`` over i;
  ``g1[i, j]`` from +0, terms ``g2[i, a] * W2[j, a]`` over a, then ``+0`` unless ``h1[i, j] > 0``;
  ``db1``, ``dW1`` the same with ``g1`` and ``h0``; ``g0[i, k]`` from +0, terms
  ``g1[i, j] * W1[k, j]`` over j, then ``+0`` unless ``h0[i, k] > 0``; ``dbc[f]`` from +0, terms
  ``g0[i, y, x, f]`` over ``(i, y, x)`` lexicographic; ``dWc[t, f]`` from +0, terms
  ``x[i, y + ky, x + kx, c] * g0[i, y, x, f]`` over ``(i, y, x)`` lexicographic. No gradient of
  the input is computed.

Terms left out, so every value is the full chain above bit for bit, for any input (NaN and
inf included; ``tests/agents/test_convnet.py`` checks it against scalar loops of the full
chains):

- a product with a zero factor is ``+-0`` when the other factor is finite. A sum from +0 is
  never -0 (only ``-0 + -0`` is), so adding ``+-0`` to it changes nothing. A sum from a bias is
  -0 only while the bias is -0 and every term so far was ``+-0``; then leaving zero terms out
  can change only the sign of a zero result, and the ReLU after it makes both ``+0``;
- so zero terms are left out of the two ReLU layers' forward sums and of backward sums from
  +0, never where the other factor may be inf or NaN (zero times either is NaN): each call
  checks ``Wc`` (whole), each row of ``W1``, each batch row of ``g1`` and of ``g0``, and keeps
  every term of a non-finite one. The output layer's sums (the Q-values) keep every term.

Where: the convolution skips the zero input pixels; the first dense layer takes rows four at
a time (each weight row loaded once for the four) and skips a k where all four rows have
``h0[k] = 0`` (a row's zero terms that the others need are added, the same by the above);
``dW1`` skips the rows with ``h0[i, k] = 0``; ``dWc`` skips the zero input pixels; ``g0`` is not
computed for four k where the ReLU mask is zero for all 32 batch rows of a block. MinAtar's
inputs are mostly zeros and so is about half of each ReLU layer: that is much of the speed.

How the loops are written (none of it changes an operation, only where values live or how
they are loaded): the hot loops run in kernels of their own and keep their sums in small
fixed-size buffers in the kernel's stack frame (``_stack_f32``), which the compiler knows
nothing else points to, so it keeps them in vector registers across the terms; their
innermost index is a bare loop variable over a view of a fixed chunk of 64 or 16 values
(an index it cannot prove non-negative costs a wraparound select that turns vector loads
into gathers); ``g0`` has the batch rows across the vector lanes, each lane its own row's
chain; the convolution's 16-channel updates are explicit 16-lane operations (``_axpy16``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from llvmlite import ir
from numba import carray, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from perdpp.agents.seeds import STREAM_INIT, stream_seed

#: The convolution's kernel size (the paper's 3x3).
KERNEL = 3


@intrinsic
def _stack_f32(typingctx, size):  # pragma: no cover - numba
    """A pointer to ``size`` (a literal int) float32 values in the calling kernel's stack frame, uninitialised.

    Lives as long as the kernel's frame: only for kernels that wrap it in ``carray`` and keep it local."""
    if not isinstance(size, types.IntegerLiteral):
        return None
    n = int(size.literal_value)

    def codegen(context, builder, signature, args):
        buf = cgutils.alloca_once(builder, ir.ArrayType(ir.FloatType(), n))
        return builder.bitcast(buf, ir.PointerType(ir.FloatType()))

    return types.CPointer(types.float32)(size), codegen


@intrinsic
def _axpy16(typingctx, dst, di, src, si, f0, v):  # pragma: no cover - numba
    """``dst[di, f0 + l] = dst[di, f0 + l] + v * src[si, f0 + l]`` for l < 16 as one 16-lane vector load, multiply, add
    and store (IEEE float32, no fast-math flags: lane l computes exactly the scalar expression), for 2-D C-ordered
    float32 arrays with at least ``f0 + 16`` columns. The loop vectoriser would not do it: it unrolls a loop of a
    fixed 16 into scalar code, and gives a loop of a variable 16 a vector body for 64 and leftovers."""
    sig = types.void(dst, di, src, si, f0, v)

    def codegen(context, builder, signature, args):
        dst_t, src_t = signature.args[0], signature.args[2]
        d = context.make_array(dst_t)(context, builder, args[0])
        s = context.make_array(src_t)(context, builder, args[2])
        pd = cgutils.get_item_pointer(context, builder, dst_t, d, [args[1], args[4]], wraparound=False)
        ps = cgutils.get_item_pointer(context, builder, src_t, s, [args[3], args[4]], wraparound=False)
        vec = ir.VectorType(ir.FloatType(), 16)
        pdv = builder.bitcast(pd, vec.as_pointer())
        psv = builder.bitcast(ps, vec.as_pointer())
        lanes = builder.insert_element(ir.Constant(vec, ir.Undefined), args[5], ir.Constant(ir.IntType(32), 0))
        zeros = ir.Constant(ir.VectorType(ir.IntType(32), 16), [0] * 16)
        lanes = builder.shuffle_vector(lanes, ir.Constant(vec, ir.Undefined), zeros)
        total = builder.fadd(builder.load(pdv, align=4), builder.fmul(lanes, builder.load(psv, align=4)))
        builder.store(total, pdv, align=4)
        return context.get_dummy_value()

    return sig, codegen


# -- shared pieces ------------------------------------------------------------------------------------------------


@njit(inline="always")
def _all_finite(v):  # pragma: no cover - numba
    """Whether every element of the 1-D float32 ``v`` is finite (``v - v`` is +0 for those, NaN for inf and NaN)."""
    bad = False
    for j in range(v.shape[0]):
        e = v[j]
        bad |= (e - e) != np.float32(0.0)
    return not bad


@njit(inline="always")
def _relu(v):  # pragma: no cover - numba
    zero = np.float32(0.0)
    for j in range(v.shape[0]):
        e = v[j]
        v[j] = zero if e <= zero else e


@njit(inline="always")
def _compact(live, n_items, out):  # pragma: no cover - numba
    """The indices k < n_items with ``live[k]`` into ``out``, in order; their count (no branch to mispredict)."""
    n = 0
    for k in range(n_items):
        out[n] = k
        n += live[k]
    return n


@njit(inline="always")
def _nonzero(v, every, out):  # pragma: no cover - numba
    """The positions of the nonzero entries of the 1-D ``v`` (all of them if ``every``) into ``out``, in order;
    their count."""
    n = 0
    for e in range(v.shape[0]):
        out[n] = e
        n += (v[e] != np.float32(0.0)) | every
    return n


@njit(inline="always")
def _transpose(src, n_rows, n_cols, dst):  # pragma: no cover - numba
    """``dst[c, r] = src[r, c]`` for r < n_rows, c < n_cols: 16 columns at a time, so each source row gives one
    cache line and the 16 destination rows stay in cache across the source rows."""
    c16 = n_cols - n_cols % 16
    for c0 in range(0, c16, 16):
        for r in range(n_rows):
            sr = src[r, c0 : c0 + 16]
            for c in range(16):
                dst[c0 + c, r] = sr[c]
    for c in range(c16, n_cols):
        for r in range(n_rows):
            dst[c, r] = src[r, c]


@njit(inline="always")
def _pixel_table(height, width, chans):  # pragma: no cover - numba
    """``[H * W * C, 3]``: the ``(iy, ix, c)`` of each flat input index (divisions once per call, not per pixel)."""
    tab = np.empty((height * width * chans, 3), np.int64)
    for iy in range(height):
        for ix in range(width):
            for c in range(chans):
                e = (iy * width + ix) * chans + c
                tab[e, 0] = iy
                tab[e, 1] = ix
                tab[e, 2] = c
    return tab


@njit(inline="always")
def _lanes_axpy(dst, di, src, si, v):  # pragma: no cover - numba
    """``dst[di, f] = dst[di, f] + v * src[si, f]`` for every f: 16 at a time, then one by one."""
    feats = dst.shape[1]
    f16 = feats - feats % 16
    for f0 in range(0, f16, 16):
        _axpy16(dst, di, src, si, f0, v)
    for f in range(f16, feats):
        dst[di, f] = dst[di, f] + v * src[si, f]


@njit(inline="always")
def _scatter_taps(dst, src, v, e, tab, ow, oh, dst_is_out):  # pragma: no cover - numba
    """For pixel ``e`` = ``(iy, ix, c)`` with value v and each tap ``(ky, kx)`` whose output ``(iy - ky, ix - kx)``
    exists: the convolution's ``out[pos] += v * Wc[t]`` (``dst_is_out``) or the weight gradient's
    ``dWc[t] += v * g0[pos]``, ``t = (ky * 3 + kx) * C + c``, ``pos = (iy - ky) * OW + ix - kx``."""
    iy, ix, c = tab[e, 0], tab[e, 1], tab[e, 2]
    chans = tab[tab.shape[0] - 1, 2] + 1
    for ky in range(max(0, iy - oh + 1), min(KERNEL, iy + 1)):
        for kx in range(max(0, ix - ow + 1), min(KERNEL, ix + 1)):
            t = (ky * KERNEL + kx) * chans + c
            pos = (iy - ky) * ow + ix - kx
            if dst_is_out:
                _lanes_axpy(dst, pos, src, t, v)
            else:
                _lanes_axpy(dst, t, src, pos, v)


# -- forward ------------------------------------------------------------------------------------------------------


@njit(inline="always")
def _conv_row(xr, wc, bc, out, skip_zero, pix, tab, ow):  # pragma: no cover - numba
    """One row's convolution and ReLU: ``out [OH * OW, F]`` from the row ``xr [H * W * C]``, ``wc [9C, F]``, ``bc [F]``.

    Each nonzero input pixel adds its products to the up to nine outputs whose patch holds it.
    Pixels go in the input's order, ``(iy, ix, c)`` row-major; one output ``(y, x)`` gets its
    pixels ``(y + ky, x + kx, c)`` so in ``(ky, kx, c)`` order, the documented one. With
    ``skip_zero`` False (a non-finite ``Wc``) every pixel goes in."""
    for pos in range(out.shape[0]):
        for f in range(out.shape[1]):
            out[pos, f] = bc[f]
    oh = out.shape[0] // ow
    n = _nonzero(xr, not skip_zero, pix)
    for u in range(n):
        e = pix[u]
        _scatter_taps(out, wc, xr[e], e, tab, ow, oh, True)
    _relu(out.reshape(out.size))


@njit(inline="always")
def _dense4_chunk(w, c, ks, n_ks, x0, x1, x2, x3, bias, a0, a1, a2, a3, y0, y1, y2, y3):  # pragma: no cover
    """Outputs ``64 c .. 64 c + 63`` of four rows: ``y_r[c, j] = bias[c, j] + sum x_r[k] * w[k, c, j]`` over the k in
    ``ks[:n_ks]`` in order, each weight row loaded once for the four rows, the sums in ``a0 .. a3``."""
    for j in range(64):
        b = bias[c, j]
        a0[j] = b
        a1[j] = b
        a2[j] = b
        a3[j] = b
    for t in range(n_ks):
        k = ks[t]
        v0 = x0[k]
        v1 = x1[k]
        v2 = x2[k]
        v3 = x3[k]
        for j in range(64):
            wj = w[k, c, j]
            a0[j] = a0[j] + v0 * wj
            a1[j] = a1[j] + v1 * wj
            a2[j] = a2[j] + v2 * wj
            a3[j] = a3[j] + v3 * wj
    for j in range(64):
        y0[c, j] = a0[j]
        y1[c, j] = a1[j]
        y2[c, j] = a2[j]
        y3[c, j] = a3[j]


@njit(cache=True, nogil=True)
def _dense4_rows(w, ks, n_ks, x0, x1, x2, x3, bias, y0, y1, y2, y3):  # pragma: no cover - numba
    """Four rows of the first dense layer: ``y_r = bias + sum x_r[k] w[k]`` over the k in ``ks[:n_ks]`` in order, in
    chunks of 64 outputs (``w [fan_in, chunks, 64]``, ``bias`` and the ``y_r`` ``[chunks, 64]``)."""
    a0 = carray(_stack_f32(64), 64)
    a1 = carray(_stack_f32(64), 64)
    a2 = carray(_stack_f32(64), 64)
    a3 = carray(_stack_f32(64), 64)
    for c in range(w.shape[1]):
        _dense4_chunk(w, c, ks, n_ks, x0, x1, x2, x3, bias, a0, a1, a2, a3, y0, y1, y2, y3)


@njit(cache=True, nogil=True)
def _dense1_row(w, ks, n_ks, xr, bias, y):  # pragma: no cover - numba
    """:func:`_dense4_rows` for one row."""
    acc = carray(_stack_f32(64), 64)
    for c in range(w.shape[1]):
        for j in range(64):
            acc[j] = bias[c, j]
        for t in range(n_ks):
            k = ks[t]
            v = xr[k]
            for j in range(64):
                acc[j] = acc[j] + v * w[k, c, j]
        for j in range(64):
            y[c, j] = acc[j]


@njit(inline="always")
def _dense_plain(w, ks, n_ks, xr, bias, y):  # pragma: no cover - numba
    """:func:`_dense1_row` for a width not a multiple of 64 (``w [fan_in, width]``), summed in ``y``."""
    for j in range(w.shape[1]):
        y[j] = bias[j]
    for t in range(n_ks):
        k = ks[t]
        v = xr[k]
        wk = w[k]
        for j in range(w.shape[1]):
            y[j] = y[j] + v * wk[j]


@njit(cache=True, nogil=True)
def _output_rows(h, w, bias, q):  # pragma: no cover - numba
    """The output layer, every term: ``q[i, a] = bias[a] + sum_k h[i, k] * w[k, a]`` (k in order) for the rows of
    ``h [N, hidden]``, with ``w [hidden, chunks, 16]`` and ``bias [chunks, 16]`` the weights padded with zeros to
    whole chunks of 16 actions (one vector); four rows at a time (the last group repeats its last row)."""
    n_rows, hidden, n_act = h.shape[0], h.shape[1], q.shape[1]
    a0 = carray(_stack_f32(16), 16)
    a1 = carray(_stack_f32(16), 16)
    a2 = carray(_stack_f32(16), 16)
    a3 = carray(_stack_f32(16), 16)
    for i in range(0, n_rows, 4):
        r1, r2, r3 = min(i + 1, n_rows - 1), min(i + 2, n_rows - 1), min(i + 3, n_rows - 1)
        h0, h1, h2, h3 = h[i], h[r1], h[r2], h[r3]
        for c in range(w.shape[1]):
            for l in range(16):
                b = bias[c, l]
                a0[l] = b
                a1[l] = b
                a2[l] = b
                a3[l] = b
            for k in range(hidden):
                v0, v1, v2, v3 = h0[k], h1[k], h2[k], h3[k]
                for l in range(16):
                    wl = w[k, c, l]
                    a0[l] = a0[l] + v0 * wl
                    a1[l] = a1[l] + v1 * wl
                    a2[l] = a2[l] + v2 * wl
                    a3[l] = a3[l] + v3 * wl
            for l in range(min(16, n_act - 16 * c)):
                q[i, 16 * c + l] = a0[l]
                q[r1, 16 * c + l] = a1[l]
                q[r2, 16 * c + l] = a2[l]
                q[r3, 16 * c + l] = a3[l]


@njit(cache=True, nogil=True)
def _forward_kernel(flat, geo, x, h0, h1, q):  # pragma: no cover - numba
    """The forward pass of every seed's network (``flat [S, n]``) on ``x [S, N, H * W * C]``.

    Writes ``h0 [S, N, OH * OW * F]``, ``h1 [S, N, hidden]`` (post-ReLU) and ``q [S, N, A]``; ``geo`` is
    ``ConvNet.geometry``. O(S N (OH OW 9 C F + OH OW F hidden + hidden A)) at most, less the
    terms left out. The order and the terms left out are the module docstring's.
    """
    height, width, chans, feats, hidden, n_act = geo[0], geo[1], geo[2], geo[3], geo[4], geo[5]
    o_wc, o_bc, o_w1, o_b1, o_w2, o_b2 = geo[6], geo[7], geo[8], geo[9], geo[10], geo[11]
    oh, ow = height - 2, width - 2
    d = oh * ow * feats
    n_seeds, n_rows = x.shape[0], x.shape[1]
    chunked = hidden % 64 == 0
    n_chunks = hidden // 64 if chunked else 1
    a_chunks = (n_act + 15) // 16
    pix = np.empty(height * width * chans, np.int64)
    tab = _pixel_table(height, width, chans)
    fin = np.empty(d, np.bool_)
    live = np.empty(d, np.bool_)
    ks = np.empty(d, np.int64)
    w2p = np.zeros((hidden, a_chunks, 16), np.float32)  # W2 and b2 padded with zeros to whole 16-action chunks
    b2p = np.zeros((a_chunks, 16), np.float32)
    for s in range(n_seeds):
        p = flat[s]
        wc = p[o_wc : o_wc + KERNEL * KERNEL * chans * feats].reshape(KERNEL * KERNEL * chans, feats)
        bc = p[o_bc : o_bc + feats]
        w1 = p[o_w1 : o_w1 + d * hidden].reshape(d, hidden)
        b1 = p[o_b1 : o_b1 + hidden]
        w2 = p[o_w2 : o_w2 + hidden * n_act].reshape(hidden, n_act)
        b2 = p[o_b2 : o_b2 + n_act]
        skip_zero = _all_finite(wc.reshape(wc.size))
        for i in range(n_rows):
            _conv_row(x[s, i], wc, bc, h0[s, i].reshape(oh * ow, feats), skip_zero, pix, tab, ow)
        # First dense layer: four rows at a time over the k any of them needs, then the rest one by one,
        # in chunks of 64 outputs when the width allows, else plainly.
        for k in range(d):
            fin[k] = _all_finite(w1[k])
        w1c = w1.reshape(d, n_chunks, 64 if chunked else hidden)
        b1c = b1.reshape(n_chunks, 64 if chunked else hidden)
        full = n_rows - n_rows % 4 if chunked else 0
        for i in range(0, full, 4):
            x0, x1, x2, x3 = h0[s, i], h0[s, i + 1], h0[s, i + 2], h0[s, i + 3]
            for k in range(d):
                live[k] = (x0[k] != 0) | (x1[k] != 0) | (x2[k] != 0) | (x3[k] != 0) | (not fin[k])
            n = _compact(live, d, ks)
            y0, y1 = h1[s, i].reshape(n_chunks, 64), h1[s, i + 1].reshape(n_chunks, 64)
            y2, y3 = h1[s, i + 2].reshape(n_chunks, 64), h1[s, i + 3].reshape(n_chunks, 64)
            _dense4_rows(w1c, ks, n, x0, x1, x2, x3, b1c, y0, y1, y2, y3)
        for i in range(full, n_rows):
            xr = h0[s, i]
            for k in range(d):
                live[k] = (xr[k] != 0) | (not fin[k])
            n = _compact(live, d, ks)
            if chunked:
                _dense1_row(w1c, ks, n, xr, b1c, h1[s, i].reshape(n_chunks, 64))
            else:
                _dense_plain(w1, ks, n, xr, b1, h1[s, i])
        for i in range(n_rows):
            _relu(h1[s, i])
        for k in range(hidden):
            for a in range(n_act):
                w2p[k, a // 16, a % 16] = w2[k, a]
        for a in range(n_act):
            b2p[a // 16, a % 16] = b2[a]
        if n_rows > 0:
            _output_rows(h1[s], w2p, b2p, q[s])


# -- backward -----------------------------------------------------------------------------------------------------


@njit(inline="always")
def _wgrad_pair(g, c, rows, n, hk, acc, out):  # pragma: no cover - numba
    """``out[c + u, j] = sum hk[i] * g[i, c + u, j]`` (from +0) over the batch rows i in ``rows[:n]`` in order, for
    the chunks ``c`` and ``c + 1`` of 64 (u = 0, 1), summed in ``acc``."""
    for j in range(128):
        acc[j] = np.float32(0.0)
    for t in range(n):
        i = rows[t]
        v = hk[i]
        for j in range(64):
            acc[j] = acc[j] + v * g[i, c, j]
            acc[64 + j] = acc[64 + j] + v * g[i, c + 1, j]
    for j in range(64):
        out[c, j] = acc[j]
        out[c + 1, j] = acc[64 + j]


@njit(cache=True, nogil=True)
def _wgrad(g, h0t, fin, dw):  # pragma: no cover - numba
    """The first dense layer's weight gradient ``dw [fan_in, chunks, 64]``: ``dw[k, j] = sum h0[i, k] * g[i, j]`` from
    +0 over the batch rows i in order (``g [B, chunks, 64]``, ``h0t [fan_in, >= B]`` the inputs transposed),
    leaving out the rows with ``h0[i, k] = 0`` whose ``g`` row is finite (``fin``)."""
    batch, n_chunks = g.shape[0], g.shape[1]
    acc = carray(_stack_f32(128), 128)
    rows = np.empty(max(batch, 1), np.int64)
    live = np.empty(max(batch, 1), np.bool_)
    for k in range(h0t.shape[0]):
        hk = h0t[k]
        for i in range(batch):
            live[i] = (hk[i] != np.float32(0.0)) | (not fin[i])
        n = _compact(live, batch, rows)
        out = dw[k]
        for c in range(0, n_chunks - 1, 2):
            _wgrad_pair(g, c, rows, n, hk, acc, out)
        if n_chunks % 2:  # the last chunk alone
            c = n_chunks - 1
            for j in range(64):
                acc[j] = np.float32(0.0)
            for t in range(n):
                v = hk[rows[t]]
                for j in range(64):
                    acc[j] = acc[j] + v * g[rows[t], c, j]
            for j in range(64):
                out[c, j] = acc[j]


@njit(inline="always")
def _g0_tile(w1, k, g1t, b, c00, c01, c10, c11, c20, c21, c30, c31):  # pragma: no cover - numba
    """``c_m_u[l] = sum_j g1[i, j] * W1[k + m, j]`` (j = 0, 1, ..., from +0) for m < 4 and the batch rows
    ``i = 16 (b + u) + l`` (``g1t [blocks, hidden, 16]`` the gradient with the rows across the lanes)."""
    zero = np.float32(0.0)
    for l in range(16):
        c00[l] = zero
        c01[l] = zero
        c10[l] = zero
        c11[l] = zero
        c20[l] = zero
        c21[l] = zero
        c30[l] = zero
        c31[l] = zero
    for j in range(w1.shape[1]):
        w0 = w1[k, j]
        w1_ = w1[k + 1, j]
        w2 = w1[k + 2, j]
        w3 = w1[k + 3, j]
        for l in range(16):
            ea = g1t[b, j, l]
            eb = g1t[b + 1, j, l]
            c00[l] = c00[l] + ea * w0
            c01[l] = c01[l] + eb * w0
            c10[l] = c10[l] + ea * w1_
            c11[l] = c11[l] + eb * w1_
            c20[l] = c20[l] + ea * w2
            c21[l] = c21[l] + eb * w2
            c30[l] = c30[l] + ea * w3
            c31[l] = c31[l] + eb * w3


@njit(inline="always")
def _store_masked(dst, src, mask, n):  # pragma: no cover - numba
    """``dst[l] = src[l] if mask[l] > 0 else +0`` for l < n."""
    zero = np.float32(0.0)
    for l in range(n):
        dst[l] = src[l] if mask[l] > zero else zero


@njit(cache=True, nogil=True)
def _g0_lanes(w1, g1t, b, h0t, lo, hi, g0t):  # pragma: no cover - numba
    """``g0t[k, i] = sum_j g1[i, j] * W1[k, j]`` (from +0, j in order) where ``h0t[k, i] > 0``, else +0, for the batch
    rows ``lo <= i < hi`` (at most 32: the lane blocks b and b + 1 of ``g1t``), four k at a time; a group of
    four k that the mask zeroes for all these rows is not computed."""
    zero = np.float32(0.0)
    d = w1.shape[0]
    d4 = d - d % 4
    n0, n1 = min(16, hi - lo), max(0, hi - lo - 16)
    c00 = carray(_stack_f32(16), 16)
    c01 = carray(_stack_f32(16), 16)
    c10 = carray(_stack_f32(16), 16)
    c11 = carray(_stack_f32(16), 16)
    c20 = carray(_stack_f32(16), 16)
    c21 = carray(_stack_f32(16), 16)
    c30 = carray(_stack_f32(16), 16)
    c31 = carray(_stack_f32(16), 16)
    for k in range(0, d4, 4):
        needed = False
        for m in range(4):
            hk = h0t[k + m, lo:hi]
            for i in range(hi - lo):
                needed |= hk[i] > zero
        if not needed:
            for m in range(4):
                gk = g0t[k + m, lo:hi]
                for i in range(hi - lo):
                    gk[i] = zero
            continue
        _g0_tile(w1, k, g1t, b, c00, c01, c10, c11, c20, c21, c30, c31)
        for m, ca, cb in ((0, c00, c01), (1, c10, c11), (2, c20, c21), (3, c30, c31)):
            _store_masked(g0t[k + m, lo : lo + 16], ca, h0t[k + m, lo : lo + 16], n0)
            _store_masked(g0t[k + m, lo + 16 : lo + 32], cb, h0t[k + m, lo + 16 : lo + 32], n1)
    for k in range(d4, d):  # the last d % 4, one k and one row at a time
        for i in range(lo, hi):
            t = zero
            if h0t[k, i] > zero:
                for j in range(w1.shape[1]):
                    t = t + g1t[i // 16, j, i % 16] * w1[k, j]
            g0t[k, i] = t


@njit(cache=True, nogil=True)
def _output_grads(g2, h1, w2, dw2, db2, g1, fin, w2t, dw2t):  # pragma: no cover - numba
    """The output layer's gradients of one network: ``db2``, ``dW2`` (every term, by columns in ``dw2t``) and
    ``g1 = g2 W2^T`` masked by ``h1 > 0`` with ``fin[i]`` whether its row i is finite."""
    zero = np.float32(0.0)
    batch, n_act = g2.shape
    hidden = h1.shape[1]
    for a in range(n_act):
        db2[a] = zero
        dta = dw2t[a]
        wta = w2t[a]
        for k in range(hidden):
            dta[k] = zero
            wta[k] = w2[k, a]
    for i in range(batch):
        hi = h1[i]
        for a in range(n_act):
            ga = g2[i, a]
            db2[a] = db2[a] + ga
            dta = dw2t[a]
            for k in range(hidden):
                dta[k] = dta[k] + hi[k] * ga
    for k in range(hidden):
        for a in range(n_act):
            dw2[k, a] = dw2t[a, k]
    for i in range(batch):
        gi = g1[i]
        for j in range(hidden):
            gi[j] = zero
        for a in range(n_act):
            ga = g2[i, a]
            wta = w2t[a]
            for j in range(hidden):
                gi[j] = gi[j] + ga * wta[j]
        hi = h1[i]
        for j in range(hidden):
            gi[j] = gi[j] if hi[j] > zero else zero
        fin[i] = _all_finite(gi)


@njit(cache=True, nogil=True)
def _conv_grads(x, g0, dwc, dbc, tab, oh, ow, pix):  # pragma: no cover - numba
    """The convolution's gradients of one network from ``g0 [B, >= OH * OW * F]`` (rows) and its input ``x [B, ...]``:
    ``dbc`` over ``(i, y, x)``, ``dWc`` from the nonzero input pixels (the forward pass's scatter)."""
    zero = np.float32(0.0)
    batch = x.shape[0]
    n_taps, feats = dwc.shape
    n_pos = oh * ow
    d = n_pos * feats
    for f in range(feats):
        dbc[f] = zero
    for i in range(batch):
        gi = g0[i, :d].reshape(n_pos, feats)
        for pos in range(n_pos):
            gp = gi[pos]
            for f in range(feats):
                dbc[f] = dbc[f] + gp[f]
    for t in range(n_taps):
        dt = dwc[t]
        for f in range(feats):
            dt[f] = zero
    for i in range(batch):
        xr = x[i]
        gi = g0[i, :d].reshape(n_pos, feats)
        n = _nonzero(xr, not _all_finite(g0[i, :d]), pix)
        for u in range(n):
            e = pix[u]
            _scatter_taps(dwc, gi, xr[e], e, tab, ow, oh, False)


@njit(cache=True, nogil=True)
def _backward_kernel(flat, geo, x, h0, h1, g2, grad, g1, g1t, h0t, g0t, g0):  # pragma: no cover - numba
    """Every parameter's gradient into ``grad [S, n]`` (the parameters' layout) from ``g2`` = dLoss/dq ``[S, B, A]``
    and the forward pass's ``x``, ``h0``, ``h1`` on the batch; the order of the module docstring.

    ``g0`` (the gradient at the convolution's output) is computed with the batch rows across the
    vector lanes (each lane its own row's sum over j in order) into ``g0t [k, i]``, then transposed
    for the convolution's scatter. The rest are the caller's scratch buffers (``ConvNet._scratch``):
    ``g1 [B, hidden]``, ``g1t [blocks, hidden, 16]``, ``h0t`` and ``g0t [OH OW F, 16 blocks]``, ``g0 [B, > OH OW F]``.
    O(S B (OH OW F hidden + OH OW 9 C F + hidden A)) at most.
    """
    height, width, chans, feats, hidden, n_act = geo[0], geo[1], geo[2], geo[3], geo[4], geo[5]
    o_wc, o_bc, o_w1, o_b1, o_w2, o_b2 = geo[6], geo[7], geo[8], geo[9], geo[10], geo[11]
    oh, ow = height - 2, width - 2
    d = oh * ow * feats
    n_taps = KERNEL * KERNEL * chans
    n_seeds, batch = g2.shape[0], g2.shape[1]
    zero = np.float32(0.0)
    chunked = hidden % 64 == 0
    n_chunks = hidden // 64 if chunked else 1
    n_blocks = g1t.shape[0]
    w2t = np.empty((n_act, hidden), np.float32)
    dw2t = np.empty((n_act, hidden), np.float32)
    fin = np.empty(max(batch, 1), np.bool_)
    rows = np.empty(max(batch, 1), np.int64)
    live = np.empty(max(batch, 1), np.bool_)
    pix = np.empty(height * width * chans, np.int64)
    tab = _pixel_table(height, width, chans)
    for s in range(n_seeds):
        p = flat[s]
        gr = grad[s]
        w1 = p[o_w1 : o_w1 + d * hidden].reshape(d, hidden)
        w2 = p[o_w2 : o_w2 + hidden * n_act].reshape(hidden, n_act)
        dw1 = gr[o_w1 : o_w1 + d * hidden].reshape(d, hidden)
        db1 = gr[o_b1 : o_b1 + hidden]
        _output_grads(
            g2[s],
            h1[s],
            w2,
            gr[o_w2 : o_w2 + hidden * n_act].reshape(hidden, n_act),
            gr[o_b2 : o_b2 + n_act],
            g1,
            fin,
            w2t,
            dw2t,
        )
        # First dense layer: db1, then dW1 over the batch rows with h0 nonzero at each k.
        for j in range(hidden):
            db1[j] = zero
        for i in range(batch):
            gi = g1[i]
            for j in range(hidden):
                db1[j] = db1[j] + gi[j]
        _transpose(h0[s], batch, d, h0t)
        if chunked:
            _wgrad(g1.reshape(batch, n_chunks, 64), h0t, fin, dw1.reshape(d, n_chunks, 64))
        else:
            for k in range(d):
                hk = h0t[k]
                for i in range(batch):
                    live[i] = (hk[i] != zero) | (not fin[i])
                n = _compact(live, batch, rows)
                dk = dw1[k]
                for j in range(hidden):
                    dk[j] = zero
                for u in range(n):
                    v = hk[rows[u]]
                    gi = g1[rows[u]]
                    for j in range(hidden):
                        dk[j] = dk[j] + v * gi[j]
        # g0 = g1 W1^T masked by h0 > 0, the batch rows across the lanes, 32 at a time.
        for i in range(batch):
            gi = g1[i]
            gt = g1t[i // 16]
            lane = i % 16
            for j in range(hidden):
                gt[j, lane] = gi[j]
        for b in range(0, n_blocks, 2):
            _g0_lanes(w1, g1t, b, h0t, 16 * b, min(batch, 16 * b + 32), g0t)
        _transpose(g0t, d, batch, g0)
        dwc = gr[o_wc : o_wc + n_taps * feats].reshape(n_taps, feats)
        _conv_grads(x[s], g0, dwc, gr[o_bc : o_bc + feats], tab, oh, ow, pix)


# -- the network --------------------------------------------------------------------------------------------------


def image_shape(obs_shape: Sequence[int]) -> tuple[int, int, int]:
    """``obs_shape`` as ``(H, W, C)``; the ``ValueError`` of ``agent.network = minatar`` (one line) for an
    observation that is no image this network takes."""
    shape = tuple(int(x) for x in obs_shape)
    if len(shape) != 3 or shape[0] < KERNEL or shape[1] < KERNEL or shape[2] < 1:
        raise ValueError(
            f"config key agent.network: minatar needs an image observation (height, width, channels), got "
            f"shape {shape} (valid for it: a Gymnasium id such as MinAtar/Breakout-v0)"
        )
    return shape  # type: ignore[return-value]


def param_shapes(
    in_shape: Sequence[int], n_actions: int, conv_channels: int = 16, hidden: int = 128
) -> list[tuple[int, int]]:
    """Per-seed shapes of ``[Wc, bc, W1, b1, W2, b2]`` in the flat row's order (``agents.qnet``'s convention:
    weights ``(fan_in, fan_out)``, biases ``(1, fan_out)``), so ``qnet.views`` gives the layers."""
    h, w, c = (int(v) for v in in_shape)
    if h < KERNEL or w < KERNEL or c < 1:
        raise ValueError(f"convnet: in_shape {tuple(in_shape)} must be (H, W, C) with H, W >= {KERNEL} and C >= 1")
    if n_actions < 1 or conv_channels < 1 or hidden < 1:
        raise ValueError("convnet: n_actions, conv_channels and hidden must be at least 1")
    flat_in = (h - KERNEL + 1) * (w - KERNEL + 1) * conv_channels
    return [
        (KERNEL * KERNEL * c, conv_channels),
        (1, conv_channels),
        (flat_in, hidden),
        (1, hidden),
        (hidden, n_actions),
        (1, n_actions),
    ]


def torch_module(
    in_shape: Sequence[int], n_actions: int, conv_channels: int = 16, hidden: int = 128
) -> torch.nn.Sequential:
    """The same network as a PyTorch module on NCHW input (``Conv2d``, ReLU, ``Flatten``, ``Linear``, ReLU, ``Linear``),
    constructed (so initialised) from torch's global generator; :func:`from_torch` reads it into a flat row."""
    h, w, c = (int(v) for v in in_shape)
    flat_in = (h - KERNEL + 1) * (w - KERNEL + 1) * conv_channels
    return torch.nn.Sequential(
        torch.nn.Conv2d(c, conv_channels, KERNEL),
        torch.nn.ReLU(),
        torch.nn.Flatten(),
        torch.nn.Linear(flat_in, hidden),
        torch.nn.ReLU(),
        torch.nn.Linear(hidden, n_actions),
    )


def from_torch(tensors: Sequence[torch.Tensor], in_shape: Sequence[int]) -> torch.Tensor:
    """Flat rows ``[S, n]`` from PyTorch-layout parameters, each with a leading seed axis: conv weight
    ``[S, F, C, 3, 3]``, conv bias ``[S, F]``, first Linear's weight ``[S, hidden, F * OH * OW]`` (its input
    flattened ``(f, y, x)``, as ``Flatten`` of NCHW), its bias, last Linear's weight ``[S, A, hidden]``, its bias."""
    wc, bc, w1, b1, w2, b2 = (torch.as_tensor(t, dtype=torch.float32) for t in tensors)
    h, w, _ = (int(v) for v in in_shape)
    n_seeds, feats, hidden = wc.shape[0], wc.shape[1], w1.shape[1]
    oh, ow = h - KERNEL + 1, w - KERNEL + 1
    parts = [
        wc.permute(0, 3, 4, 2, 1),  # [S, ky, kx, c, f]
        bc,
        w1.reshape(n_seeds, hidden, feats, oh, ow).permute(0, 3, 4, 2, 1),  # [S, y, x, f, hidden]
        b1,
        w2.transpose(1, 2),
        b2,
    ]
    return torch.cat([t.reshape(n_seeds, -1) for t in parts], dim=1).contiguous()


def to_torch(
    flat: np.ndarray | torch.Tensor,
    in_shape: Sequence[int],
    n_actions: int,
    conv_channels: int = 16,
    hidden: int = 128,
) -> list[torch.Tensor]:
    """The inverse of :func:`from_torch`: PyTorch-layout parameters (new tensors, leading seed axis) of flat rows."""
    flat = torch.as_tensor(np.asarray(flat, np.float32))
    n_seeds = flat.shape[0]
    h, w, c = (int(v) for v in in_shape)
    oh, ow = h - KERNEL + 1, w - KERNEL + 1
    parts, off = [], 0
    for r, cols in param_shapes(in_shape, n_actions, conv_channels, hidden):
        parts.append(flat[:, off : off + r * cols])
        off += r * cols
    if off != flat.shape[1]:
        raise ValueError(f"convnet: rows of {flat.shape[1]} parameters, this network has {off}")
    wc, bc, w1, b1, w2, b2 = parts
    return [
        wc.reshape(n_seeds, KERNEL, KERNEL, c, conv_channels).permute(0, 4, 3, 1, 2).contiguous(),
        bc.clone(),
        w1.reshape(n_seeds, oh, ow, conv_channels, hidden)
        .permute(0, 4, 3, 1, 2)
        .reshape(n_seeds, hidden, -1)
        .contiguous(),
        b1.clone(),
        w2.reshape(n_seeds, hidden, n_actions).transpose(1, 2).contiguous(),
        b2.clone(),
    ]


def init_flat(
    seeds: Sequence[int], in_shape: Sequence[int], n_actions: int, conv_channels: int = 16, hidden: int = 128
) -> torch.Tensor:
    """Initial parameters of every seed, flat ``[S, n]`` (this module's layout).

    PyTorch's default distribution for ``Conv2d`` and ``Linear``, ``U(-1/sqrt(fan_in),
    1/sqrt(fan_in))`` for weights and biases (the convolution's fan-in is ``9 C``), drawn
    as ``agents.qnet.init_flat`` draws it: seed s from its own ``torch.Generator`` seeded
    with ``stream_seed(s, STREAM_INIT)``, each parameter in this layout's order as
    ``(torch.rand(size) * 2 - 1) * bound``. Not ``torch.nn.init``'s own calls: their
    ``uniform_`` rounds differently under another ATen vector capability (a fresh module
    differs under ``ATEN_CPU_CAPABILITY=default``), while ``torch.rand`` and elementwise
    scaling round the same everywhere. So a seed gets the same network in any group and
    on any CPU.
    """
    shapes = param_shapes(in_shape, n_actions, conv_channels, hidden)  # validates
    rows = []
    for s in seeds:
        g = torch.Generator().manual_seed(stream_seed(s, STREAM_INIT))
        parts = []
        for i, (r, c) in enumerate(shapes):
            bound = 1.0 / math.sqrt(shapes[i - (i % 2)][0])  # a bias takes its weight's fan-in
            parts.append((torch.rand(r * c, generator=g, dtype=torch.float32) * 2.0 - 1.0) * bound)
        rows.append(torch.cat(parts))
    return torch.stack(rows).contiguous()


class ConvNet:
    """Forward and backward passes of MinAtar's Q-network over flat parameter rows ``[S, n]`` (this module's layout).

    The interface of ``agents.mlp.Mlp``: ``forward`` gives the Q-values and the activations
    that ``backward`` takes back (``acts[0]`` the input, ``acts[-1]`` the penultimate features).
    ``backward`` keeps its work buffers on the instance, so one instance serves one thread at a time.
    """

    def __init__(self, in_shape: Sequence[int], n_actions: int, conv_channels: int = 16, hidden: int = 128) -> None:
        self.in_shape = tuple(int(v) for v in in_shape)
        self.n_actions = int(n_actions)
        self.conv_channels = int(conv_channels)
        self.hidden = int(hidden)
        #: ``[Wc, bc, W1, b1, W2, b2]`` as ``(rows, cols)`` (see :func:`param_shapes`).
        self.shapes = param_shapes(self.in_shape, self.n_actions, self.conv_channels, self.hidden)
        offsets, off = [], 0
        for r, c in self.shapes:
            offsets.append(off)
            off += r * c
        #: Parameters per seed (the flat row's length).
        self.param_count = off
        #: Start of each of ``Wc, bc, W1, b1, W2, b2`` in the flat row.
        self.offsets = tuple(offsets)
        h, w, c = self.in_shape
        #: Widths of ``acts``: the input, the convolution's output (``OH * OW * F``), the hidden layer.
        self.widths = (h * w * c, self.shapes[2][0], self.hidden)
        self.geometry = np.array([h, w, c, self.conv_channels, self.hidden, self.n_actions, *offsets], np.int64)
        self._buffers: dict[int, tuple[np.ndarray, ...]] = {}

    def forward(self, flat: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """Q-values ``[S, N, A]`` of the nets in ``flat [S, n]`` on ``x [S, N, H * W * C]``, and the activations
        ``[x, h0, h1]`` (``h0 [S, N, OH * OW * F]`` the convolution's post-ReLU output, ``h1 [S, N, hidden]`` the
        penultimate features); new arrays but ``x`` (as given when it is a C-ordered float32 array)."""
        flat = self._check_flat(flat)
        x = np.ascontiguousarray(x, np.float32)
        if x.ndim != 3 or x.shape[0] != flat.shape[0] or x.shape[2] != self.widths[0]:
            raise ValueError(f"convnet: x must be [{flat.shape[0]}, N, {self.widths[0]}], got {list(x.shape)}")
        s, n = x.shape[0], x.shape[1]
        h0 = np.empty((s, n, self.widths[1]), np.float32)
        h1 = np.empty((s, n, self.hidden), np.float32)
        q = np.empty((s, n, self.n_actions), np.float32)
        _forward_kernel(flat, self.geometry, x, h0, h1, q)
        return q, [x, h0, h1]

    def backward(self, flat: np.ndarray, acts: Sequence[np.ndarray], grad_out: np.ndarray, grad: np.ndarray) -> None:
        """Every parameter's gradient into ``grad [S, n]`` from ``grad_out`` = dLoss/dQ ``[S, B, A]`` and the
        activations ``forward`` gave on those B rows (or rows picked from them)."""
        flat = self._check_flat(flat)
        x, h0, h1 = (np.ascontiguousarray(a, np.float32) for a in acts)
        grad_out = np.ascontiguousarray(grad_out, np.float32)
        s, batch = grad_out.shape[0], grad_out.shape[1] if grad_out.ndim == 3 else -1
        expected = [(s, batch, self.n_actions), (s, batch, self.widths[0]), (s, batch, self.widths[1])]
        if [grad_out.shape, x.shape, h0.shape] != expected or h1.shape != (s, batch, self.hidden) or s != len(flat):
            raise ValueError(
                f"convnet: grad_out {list(grad_out.shape)} and acts {[list(a.shape) for a in (x, h0, h1)]} do not "
                f"match {len(flat)} networks and a batch of B rows: [S, B, {self.n_actions}] and [S, B, widths]"
            )
        if grad.shape != flat.shape or grad.dtype != np.float32 or not grad.flags.c_contiguous:
            raise ValueError(f"convnet: grad must be a C-ordered float32 array of shape {flat.shape}")
        _backward_kernel(flat, self.geometry, x, h0, h1, grad_out, grad, *self._scratch(grad_out.shape[1]))

    def _scratch(self, batch: int) -> tuple[np.ndarray, ...]:
        """The backward pass's work buffers for a batch of ``batch`` rows, kept between calls (see ``_backward_kernel``;
        the padding lanes of ``g1t`` and ``h0t`` must stay +0, and the kernel writes only the others)."""
        if batch not in self._buffers:
            blocks = (batch + 31) // 32 * 2
            d = self.widths[1]
            self._buffers = {
                batch: (
                    np.zeros((batch, self.hidden), np.float32),
                    np.zeros((blocks, self.hidden, 16), np.float32),
                    np.zeros((d, 16 * blocks), np.float32),
                    np.zeros((d, 16 * blocks), np.float32),
                    np.zeros((batch, d + 16), np.float32),
                )
            }
        return self._buffers[batch]

    def _check_flat(self, flat: np.ndarray) -> np.ndarray:
        flat = np.ascontiguousarray(flat, np.float32)
        if flat.ndim != 2 or flat.shape[1] != self.param_count:
            raise ValueError(f"convnet: flat must be [S, {self.param_count}], got {list(flat.shape)}")
        return flat
