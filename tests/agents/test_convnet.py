"""The MinAtar Q-network's numba kernels: bit for bit against scalar loops of their documented order, close to torch."""

from __future__ import annotations

import hashlib
import math
import os

import numpy as np
import pytest
import torch
import torch.nn.functional as tf
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp.agents import convnet, qnet
from perdpp.agents.seeds import STREAM_INIT, stream_seed

F = np.float32
ZERO = F(0.0)
MINATAR = (10, 10, 4)


def bits_equal(a: np.ndarray, b: np.ndarray) -> bool:
    """Same shape and the same float32 bit patterns (+0 and -0 differ; any NaN equals any NaN, since which of two
    NaN payloads an addition keeps depends on its operand order, which IEEE leaves open)."""
    a, b = np.ascontiguousarray(a, np.float32), np.ascontiguousarray(b, np.float32)
    if a.shape != b.shape or not np.array_equal(np.isnan(a), np.isnan(b)):
        return False
    ok = ~np.isnan(a)
    return np.array_equal(a[ok].view(np.uint32), b[ok].view(np.uint32))


def layers(flat_row: np.ndarray, net: convnet.ConvNet) -> list[np.ndarray]:
    """``[Wc, bc, W1, b1, W2, b2]`` of one flat row as 2-D views (``param_shapes``)."""
    return [flat_row[o : o + r * c].reshape(r, c) for o, (r, c) in zip(net.offsets, net.shapes)]


# -- scalar references of the module docstring's order -------------------------------------------------------------


def ref_forward(net: convnet.ConvNet, flat: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Q-values and ``[x, h0, h1]``, every sum in full, one float32 operation at a time."""
    h, w, c = net.in_shape
    oh, ow, feats, hid, n_act = h - 2, w - 2, net.conv_channels, net.hidden, net.n_actions
    n_seeds, n_rows = x.shape[:2]
    h0 = np.empty((n_seeds, n_rows, oh * ow * feats), np.float32)
    h1 = np.empty((n_seeds, n_rows, hid), np.float32)
    q = np.empty((n_seeds, n_rows, n_act), np.float32)
    for s, i in np.ndindex(n_seeds, n_rows):
        wc, bc, w1, b1, w2, b2 = layers(flat[s], net)
        img = x[s, i].reshape(h, w, c)
        for y, xx, f in np.ndindex(oh, ow, feats):
            z = bc[0, f]
            for ky, kx, ch in np.ndindex(3, 3, c):
                z = F(z + F(img[y + ky, xx + kx, ch] * wc[(ky * 3 + kx) * c + ch, f]))
            h0[s, i, (y * ow + xx) * feats + f] = ZERO if z <= ZERO else z
        for j in range(hid):
            z = b1[0, j]
            for k in range(h0.shape[2]):
                z = F(z + F(h0[s, i, k] * w1[k, j]))
            h1[s, i, j] = ZERO if z <= ZERO else z
        for a in range(n_act):
            z = b2[0, a]
            for k in range(hid):
                z = F(z + F(h1[s, i, k] * w2[k, a]))
            q[s, i, a] = z
    return q, [x, h0, h1]


def ref_backward(net: convnet.ConvNet, flat: np.ndarray, acts: list[np.ndarray], g2: np.ndarray) -> np.ndarray:
    """Every parameter's gradient, each sum in full from +0 in the documented order."""
    h, w, c = net.in_shape
    oh, ow, feats = h - 2, w - 2, net.conv_channels
    x, h0, h1 = acts
    grad = np.full_like(flat, np.nan)
    for s in range(flat.shape[0]):
        wc, bc, w1, b1, w2, b2 = layers(flat[s], net)
        dwc, dbc, dw1, db1, dw2, db2 = layers(grad[s], net)
        batch = g2.shape[1]

        def chain(terms):
            t = ZERO
            for v in terms:
                t = F(t + v)
            return t

        for a in range(net.n_actions):
            db2[0, a] = chain(g2[s, i, a] for i in range(batch))
            for k in range(net.hidden):
                dw2[k, a] = chain(F(h1[s, i, k] * g2[s, i, a]) for i in range(batch))
        g1 = np.empty((batch, net.hidden), np.float32)
        for i, j in np.ndindex(g1.shape):
            t = chain(F(g2[s, i, a] * w2[j, a]) for a in range(net.n_actions))
            g1[i, j] = t if h1[s, i, j] > ZERO else ZERO
        for j in range(net.hidden):
            db1[0, j] = chain(g1[i, j] for i in range(batch))
            for k in range(w1.shape[0]):
                dw1[k, j] = chain(F(h0[s, i, k] * g1[i, j]) for i in range(batch))
        g0 = np.empty((batch, w1.shape[0]), np.float32)
        for i, k in np.ndindex(g0.shape):
            t = chain(F(g1[i, j] * w1[k, j]) for j in range(net.hidden))
            g0[i, k] = t if h0[s, i, k] > ZERO else ZERO
        g0 = g0.reshape(batch, oh, ow, feats)
        img = x[s].reshape(batch, h, w, c)
        for f in range(feats):
            dbc[0, f] = chain(g0[i, y, xx, f] for i, y, xx in np.ndindex(batch, oh, ow))
            for ky, kx, ch in np.ndindex(3, 3, c):
                terms = (F(img[i, y + ky, xx + kx, ch] * g0[i, y, xx, f]) for i, y, xx in np.ndindex(batch, oh, ow))
                dwc[(ky * 3 + kx) * c + ch, f] = chain(terms)
    return grad


# -- cases ----------------------------------------------------------------------------------------------------------


def make_case(
    rng: np.random.Generator,
    net: convnet.ConvNet,
    seeds: int,
    rows: int,
    density: float = 0.05,
    dense_rows: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Random flat parameters (some exactly +0 or -0, biases included) and observations: sparse 0/1 images, and
    (``dense_rows``) some rows of arbitrary floats with zeros of both signs."""
    flat = rng.normal(0.0, 0.5, (seeds, net.param_count)).astype(np.float32)
    flat[rng.random(flat.shape) < 0.05] = 0.0
    flat[rng.random(flat.shape) < 0.05] = -0.0
    x = (rng.random((seeds, rows, net.widths[0])) < density).astype(np.float32)
    if dense_rows:
        some = rng.random((seeds, rows)) < 0.3
        vals = rng.normal(size=x.shape).astype(np.float32)
        vals[rng.random(vals.shape) < 0.3] = -0.0
        x[some] = vals[some]
    return flat, x


def grad_of_q(rng: np.random.Generator, shape: tuple[int, ...], sparse: bool) -> np.ndarray:
    """A dLoss/dQ: DQN-like (one nonzero per row, the taken action) or dense with some zeros."""
    if sparse:
        g = np.zeros(shape, np.float32)
        s_idx, i_idx = np.indices(shape[:2])
        g[s_idx, i_idx, rng.integers(0, shape[2], shape[:2])] = rng.normal(size=shape[:2])
        return g
    g = rng.normal(size=shape).astype(np.float32)
    g[rng.random(shape) < 0.2] = 0.0
    return g


# ConvNet's (in_shape, n_actions, conv_channels, hidden): the plain paths (hidden not a multiple of 64), and the
# chunked ones (64 hidden units, two vectors of 16 actions, 16 channels).
SMALL = [((4, 5, 2), 3, 3, 5), ((5, 4, 1), 1, 2, 7)]
CHUNKED = ((5, 5, 3), 17, 16, 64)


@settings(deadline=None, max_examples=20)
@given(
    config=st.sampled_from(SMALL),
    seeds=st.integers(1, 3),
    rows=st.integers(1, 9),
    sparse=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_forward_and_backward_match_scalar_order(config: tuple, seeds: int, rows: int, sparse: bool, seed: int) -> None:
    """Q-values, activations and every gradient are the documented float32 chains, bit for bit."""
    rng = np.random.default_rng(seed)
    net = convnet.ConvNet(*config)
    flat, x = make_case(rng, net, seeds, rows, density=0.3)
    (q, acts), (q_ref, acts_ref) = net.forward(flat, x), ref_forward(net, flat, x)
    assert bits_equal(q, q_ref) and all(bits_equal(a, b) for a, b in zip(acts, acts_ref))
    g2 = grad_of_q(rng, q.shape, sparse)
    grad = np.full_like(flat, 7.0)
    net.backward(flat, acts, g2, grad)
    assert bits_equal(grad, ref_backward(net, flat, acts_ref, g2))


def test_chunked_paths_match_scalar_order() -> None:
    """The same on the shapes that take the vector paths: four-row groups and a single row, two 16-action chunks,
    16 channels, 64 hidden units; a batch of 6 (one padded block of lanes)."""
    rng = np.random.default_rng(3)
    net = convnet.ConvNet(*CHUNKED)
    flat, x = make_case(rng, net, 2, 6, density=0.1)
    (q, acts), (q_ref, acts_ref) = net.forward(flat, x), ref_forward(net, flat, x)
    assert bits_equal(q, q_ref) and all(bits_equal(a, b) for a, b in zip(acts, acts_ref))
    g2 = grad_of_q(rng, q.shape, sparse=False)
    grad = np.full_like(flat, np.nan)
    net.backward(flat, acts, g2, grad)
    assert bits_equal(grad, ref_backward(net, flat, acts_ref, g2))


NON_FINITE = ((4, 4, 2), 3, 4, 64)  # small, but on the chunked paths


@pytest.mark.parametrize("batch", [1, 16, 17, 37])
def test_batches_across_lane_blocks_match_scalar_order(batch: int) -> None:
    """The backward pass puts 16 batch rows to a vector and takes them 32 at a time: a batch of one, one whole block,
    a block and a row, two pairs of blocks with padding; bit for bit."""
    rng = np.random.default_rng(batch)
    net = convnet.ConvNet(*NON_FINITE)
    flat, x = make_case(rng, net, 2, batch, density=0.2)
    q, acts = net.forward(flat, x)
    g2 = grad_of_q(rng, q.shape, sparse=batch % 2 == 1)
    grad = np.full_like(flat, 7.0)
    net.backward(flat, acts, g2, grad)
    assert bits_equal(grad, ref_backward(net, flat, ref_forward(net, flat, x)[1], g2))


@pytest.mark.parametrize("value", [np.inf, -np.inf, np.nan])
@pytest.mark.parametrize("where", ["wc", "bc", "w1", "b1", "w2", "x", "g2"])
def test_non_finite_values_give_the_full_chains(where: str, value: float) -> None:
    """An inf or NaN anywhere (a weight, an input, dLoss/dQ) gives what the full sums give: a term left out is never
    a zero times an inf or NaN. The inf in ``W1`` goes to a row k that every input row has zero, the one a group
    of rows would skip."""
    rng = np.random.default_rng(11)
    net = convnet.ConvNet(*NON_FINITE)
    flat, x = make_case(rng, net, 1, 5, density=0.2)
    g2 = grad_of_q(rng, (1, 5, net.n_actions), sparse=True)
    names = ["wc", "bc", "w1", "b1", "w2", "b2"]
    layers(flat[0], net)[1][0, 0] = -100.0  # channel 0 is zero at every position of every row
    if where == "w1":
        layers(flat[0], net)[2][3 * net.conv_channels, 5] = value  # a weight of channel 0 at position 3
    elif where in names:
        view = layers(flat[0], net)[names.index(where)]
        view.flat[rng.integers(0, view.size)] = value
    elif where == "x":
        x[0, 2, rng.integers(0, x.shape[2])] = value
    elif where == "g2":
        g2[0, 1, 0] = value
    q, acts = net.forward(flat, x)
    grad = np.zeros_like(flat)
    net.backward(flat, acts, g2, grad)
    with np.errstate(invalid="ignore", over="ignore"):
        q_ref, acts_ref = ref_forward(net, flat, x)
        assert bits_equal(q, q_ref) and all(bits_equal(a, b) for a, b in zip(acts, acts_ref))
        assert bits_equal(grad, ref_backward(net, flat, acts_ref, g2))


# -- against torch --------------------------------------------------------------------------------------------------


def torch_pass(net: convnet.ConvNet, flat: np.ndarray, x: np.ndarray, g2: np.ndarray) -> tuple:
    """Q, ``h0``, ``h1`` (in this module's layout) and the flat gradient, by ``conv2d``/``linear`` and autograd."""
    h, w, c = net.in_shape
    params = [p.clone().requires_grad_(True) for p in convnet.to_torch(flat, *_net_args(net))]
    qs, h0s, h1s = [], [], []
    for s in range(flat.shape[0]):
        img = torch.from_numpy(x[s]).reshape(-1, h, w, c).permute(0, 3, 1, 2)
        z0 = torch.relu(tf.conv2d(img, params[0][s], params[1][s]))
        z1 = torch.relu(tf.linear(z0.flatten(1), params[2][s], params[3][s]))
        qs.append(tf.linear(z1, params[4][s], params[5][s]))
        h0s.append(z0.permute(0, 2, 3, 1).reshape(z0.shape[0], -1))
        h1s.append(z1)
    q = torch.stack(qs)
    (q * torch.from_numpy(g2)).sum().backward()
    grad = convnet.from_torch([p.grad for p in params], net.in_shape).numpy()
    return q.detach().numpy(), torch.stack(h0s).detach().numpy(), torch.stack(h1s).detach().numpy(), grad


def _net_args(net: convnet.ConvNet) -> tuple:
    return net.in_shape, net.n_actions, net.conv_channels, net.hidden


def close(ours: np.ndarray, ref: np.ndarray) -> None:
    """Within float32 rounding of sums of up to a few thousand terms."""
    scale = max(float(np.abs(ref).max()), 1e-30)
    np.testing.assert_allclose(ours, ref, rtol=1e-4, atol=2e-6 * scale)


@pytest.mark.parametrize(
    "seeds, rows, in_shape, n_actions, conv_channels, hidden",
    [
        (1, 1, MINATAR, 3, 16, 128),
        (2, 7, (10, 10, 7), 3, 16, 128),
        (3, 40, MINATAR, 6, 16, 128),
        (2, 33, (9, 8, 2), 18, 16, 128),
        (2, 6, (7, 6, 3), 4, 5, 70),
    ],
)
def test_close_to_torch(
    seeds: int, rows: int, in_shape: tuple, n_actions: int, conv_channels: int, hidden: int
) -> None:
    """Forward (Q and both activations) and backward within float32 rounding of ``conv2d`` + ``linear`` and
    autograd on the same network (``to_torch``), PyTorch-initialised, sparse MinAtar-like and dense inputs."""
    rng = np.random.default_rng(seeds * 100 + rows)
    net = convnet.ConvNet(in_shape, n_actions, conv_channels, hidden)
    flat = convnet.init_flat(list(range(seeds)), in_shape, n_actions, conv_channels, hidden).numpy()
    _, x = make_case(rng, net, seeds, rows, density=0.04)
    q, (_, h0, h1) = net.forward(flat, x)
    g2 = grad_of_q(rng, q.shape, sparse=rows % 2 == 1)
    grad = np.full_like(flat, np.nan)
    net.backward(flat, [x, h0, h1], g2, grad)
    q_t, h0_t, h1_t, grad_t = torch_pass(net, flat, x, g2)
    for ours, ref in ((q, q_t), (h0, h0_t), (h1, h1_t)):
        close(ours, ref)
    for o, (r, c) in zip(net.offsets, net.shapes):
        close(grad[:, o : o + r * c], grad_t[:, o : o + r * c])


# -- independence ---------------------------------------------------------------------------------------------------


@settings(deadline=None, max_examples=20)
@given(rows=st.integers(1, 13), seed=st.integers(0, 2**32 - 1))
def test_rows_are_independent(rows: int, seed: int) -> None:
    """Any subset of rows, in any order, gives exactly those rows of the full pass (Q and activations)."""
    rng = np.random.default_rng(seed)
    net = convnet.ConvNet(MINATAR, 3)
    flat = convnet.init_flat([0, 1], MINATAR, 3).numpy()
    _, x = make_case(rng, net, 2, rows)
    q, acts = net.forward(flat, x)
    idx = rng.permutation(rows)[: rng.integers(1, rows + 1)]
    q_part, acts_part = net.forward(flat, x[:, idx])
    assert bits_equal(q_part, q[:, idx])
    assert all(bits_equal(a, b[:, idx]) for a, b in zip(acts_part, acts))


def test_seeds_are_independent_of_their_group() -> None:
    """Seed s's forward and backward numbers are the same alone and in a group of three."""
    rng = np.random.default_rng(5)
    net = convnet.ConvNet(MINATAR, 3)
    flat = convnet.init_flat([4, 5, 6], MINATAR, 3).numpy()
    _, x = make_case(rng, net, 3, 32)
    q, acts = net.forward(flat, x)
    g2 = grad_of_q(rng, q.shape, sparse=True)
    grad = np.empty_like(flat)
    net.backward(flat, acts, g2, grad)
    for s in range(3):
        q1, acts1 = net.forward(flat[s : s + 1], x[s : s + 1])
        assert bits_equal(q1, q[s : s + 1]) and all(bits_equal(a, b[s : s + 1]) for a, b in zip(acts1, acts))
        grad1 = np.empty_like(flat[s : s + 1])
        net.backward(flat[s : s + 1], acts1, g2[s : s + 1], grad1)
        assert bits_equal(grad1, grad[s : s + 1])


def test_backward_takes_picked_rows() -> None:
    """The backward pass of rows picked from a larger forward pass (as the learner does) is that of a forward pass
    on just those rows."""
    rng = np.random.default_rng(8)
    net = convnet.ConvNet(MINATAR, 3)
    flat = convnet.init_flat([0, 1], MINATAR, 3).numpy()
    _, x = make_case(rng, net, 2, 20)
    _, acts = net.forward(flat, x)
    idx = rng.permutation(20)[:9]
    _, acts_small = net.forward(flat, x[:, idx])
    g2 = grad_of_q(rng, (2, 9, 3), sparse=True)
    a, b = np.empty_like(flat), np.empty_like(flat)
    net.backward(flat, [t[:, idx] for t in acts], g2, a)
    net.backward(flat, acts_small, g2, b)
    assert bits_equal(a, b)


# -- initialisation and layout --------------------------------------------------------------------------------------


def test_init_is_qnets_draw_in_this_layout() -> None:
    """Seed s's row is ``torch.rand`` from its own generator, scaled to PyTorch's default bounds per parameter,
    bit for bit; the same in any group; within those bounds."""
    in_shape, n_act = (10, 10, 7), 3
    flat = convnet.init_flat([3, 1, 4], in_shape, n_act)
    shapes = convnet.param_shapes(in_shape, n_act)
    for row, s in enumerate([3, 1, 4]):
        g = torch.Generator().manual_seed(stream_seed(s, STREAM_INIT))
        want = [
            (torch.rand(r * c, generator=g) * 2.0 - 1.0) * (1.0 / math.sqrt(shapes[i - i % 2][0]))
            for i, (r, c) in enumerate(shapes)
        ]
        assert bits_equal(torch.cat(want).numpy(), flat[row].numpy())
    assert bits_equal(convnet.init_flat([4], in_shape, n_act).numpy()[0], flat[2].numpy())


def test_init_is_the_same_under_a_scalar_aten() -> None:
    """torch.nn.init's uniform_ rounds differently with ATen's vector capability; this init does not."""
    import subprocess
    import sys

    code = (
        "import hashlib; from perdpp.agents import convnet; "
        "print(hashlib.sha256(convnet.init_flat([0, 5], (10, 10, 4), 6).numpy().tobytes()).hexdigest())"
    )
    here = hashlib.sha256(convnet.init_flat([0, 5], (10, 10, 4), 6).numpy().tobytes()).hexdigest()
    env = {**os.environ, "ATEN_CPU_CAPABILITY": "default"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True, timeout=300)
    assert out.stdout.strip() == here


def test_init_within_pytorchs_default_bounds() -> None:
    in_shape, n_act = (10, 10, 7), 3
    flat = convnet.init_flat([3], in_shape, n_act)
    net = convnet.ConvNet(in_shape, n_act)
    fan_ins = [9 * 7, 9 * 7, 8 * 8 * 16, 8 * 8 * 16, 128, 128]
    for part, fan_in in zip(layers(flat[0].numpy(), net), fan_ins):
        assert np.abs(part).max() <= 1.0 / math.sqrt(fan_in)
        assert np.abs(part).max() > 0.9 / math.sqrt(fan_in) or part.size < 50


def test_layout_and_torch_mapping() -> None:
    """The shapes tile the flat row (``qnet.views`` reads them); ``to_torch`` and ``from_torch`` are inverses; the
    mapping is the one that makes ``conv2d`` on the NCHW image the convolution here."""
    net = convnet.ConvNet(MINATAR, 3)
    assert net.shapes == [(36, 16), (1, 16), (1024, 128), (1, 128), (128, 3), (1, 3)]
    assert net.param_count == sum(r * c for r, c in net.shapes) == 132179
    assert net.widths == (400, 1024, 128)
    flat = convnet.init_flat([0, 1], MINATAR, 3)
    views = qnet.views(flat, net.shapes)
    assert [tuple(v.shape[1:]) for v in views] == net.shapes
    tensors = convnet.to_torch(flat.numpy(), MINATAR, 3)
    assert [tuple(t.shape[1:]) for t in tensors] == [(16, 4, 3, 3), (16,), (128, 1024), (128,), (3, 128), (3,)]
    assert bits_equal(convnet.from_torch(tensors, MINATAR).numpy(), flat.numpy())
    # Wc[t = (ky, kx, c), f] is conv2d's weight[f, c, ky, kx]; W1[(y, x, f), j] is Linear's weight[j, (f, y, x)].
    wc, _, w1, _, _, _ = layers(flat[1].numpy(), net)
    assert wc[(2 * 3 + 1) * 4 + 3, 5] == tensors[0][1, 5, 3, 2, 1]
    assert w1[(6 * 8 + 2) * 16 + 9, 77] == tensors[2][1, 77, 9 * 64 + 6 * 8 + 2]


def test_nan_input_propagates() -> None:
    """A NaN pixel makes its own row's Q-values NaN and leaves the other rows finite; so does an inf."""
    net = convnet.ConvNet(MINATAR, 3)
    flat = convnet.init_flat([0, 1], MINATAR, 3).numpy()
    x = np.zeros((2, 5, 400), np.float32)
    x[1, 2, 123] = np.nan
    x[0, 4, 0] = np.inf
    q, (_, h0, _) = net.forward(flat, x)
    assert np.isnan(q[1, 2]).all() and np.isnan(h0[1, 2]).any()
    assert not np.isfinite(q[0, 4]).all()
    q[1, 2] = 0.0
    q[0, 4] = 0.0
    assert np.isfinite(q).all()


def test_bad_shapes_are_refused() -> None:
    net = convnet.ConvNet(MINATAR, 3)
    flat = np.zeros((2, net.param_count), np.float32)
    with pytest.raises(ValueError, match="x must be"):
        net.forward(flat, np.zeros((2, 3, 399), np.float32))
    with pytest.raises(ValueError, match="flat must be"):
        net.forward(flat[:, 1:], np.zeros((2, 3, 400), np.float32))
    with pytest.raises(ValueError, match="in_shape"):
        convnet.ConvNet((2, 10, 4), 3)
    q, acts = net.forward(flat, np.zeros((2, 3, 400), np.float32))
    with pytest.raises(ValueError, match="grad must be"):
        net.backward(flat, acts, np.zeros_like(q), np.zeros((2, 5), np.float32))
    with pytest.raises(ValueError, match="do not match"):
        net.backward(flat, acts, np.zeros((2, 4, 3), np.float32), np.zeros_like(flat))
    with pytest.raises(ValueError, match="do not match"):
        net.backward(
            flat, [a[:, :2] for a in acts[:2]] + [acts[2]], np.zeros((2, 2, 3), np.float32), np.zeros_like(flat)
        )


# -- timing (not a test): python tests/agents/test_convnet.py -----------------------------------------------------


def _benchmark(seeds: int = 10, batch: int = 32, channels: int = 4, n_actions: int = 3, reps: int = 200) -> None:
    """One DQN update's network work for ``seeds`` lockstep seeds (online forward on the batch, target forward on the
    next observations, online backward), and one acting step (a forward on one row per seed), against torch on one
    thread: per seed in a loop, and batched over the seeds (grouped ``conv2d`` + ``baddbmm``; ``torch.func.vmap``).
    Sparse 0/1 observations, 4 % ones. Prints the best and the median of ``reps`` timings."""
    import platform
    import time

    torch.set_num_threads(1)
    in_shape = (10, 10, channels)
    h, w, c = in_shape
    net = convnet.ConvNet(in_shape, n_actions)
    online = convnet.init_flat(list(range(seeds)), in_shape, n_actions).numpy()
    target = convnet.init_flat(list(range(100, 100 + seeds)), in_shape, n_actions).numpy()
    joint = np.ascontiguousarray(np.concatenate([online, target]))
    rng = np.random.default_rng(0)
    obs = (rng.random((seeds, batch, h * w * c)) < 0.04).astype(np.float32)
    next_obs = (rng.random((seeds, batch, h * w * c)) < 0.04).astype(np.float32)
    both = np.concatenate([obs, next_obs])
    g2 = grad_of_q(rng, (seeds, batch, n_actions), sparse=True)
    grad = np.empty_like(online)

    def ours_update() -> None:
        _, acts = net.forward(joint, both)
        net.backward(online, [a[:seeds] for a in acts], g2, grad)

    def ours_act() -> None:
        net.forward(online, obs[:, :1])

    t_on = [t.requires_grad_(True) for t in convnet.to_torch(online, in_shape, n_actions)]
    t_tg = convnet.to_torch(target, in_shape, n_actions)
    x_on = torch.from_numpy(obs).reshape(seeds, batch, h, w, c).permute(0, 1, 4, 2, 3).contiguous()
    x_tg = torch.from_numpy(next_obs).reshape(seeds, batch, h, w, c).permute(0, 1, 4, 2, 3).contiguous()
    g2_t = torch.from_numpy(g2)

    def one(p: list[torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        z = torch.relu(tf.conv2d(x, p[0], p[1]))
        return tf.linear(torch.relu(tf.linear(z.flatten(1), p[2], p[3])), p[4], p[5])

    per_seed = [[t[s].detach().clone().requires_grad_(True) for t in t_on] for s in range(seeds)]

    def torch_loop() -> None:
        for s in range(seeds):
            with torch.no_grad():
                one([t[s] for t in t_tg], x_tg[s])
            q = one(per_seed[s], x_on[s])
            torch.autograd.grad(q, per_seed[s], g2_t[s])

    def grouped(p: list[torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        n, feats = x.shape[1], p[0].shape[1]
        xs = x.transpose(0, 1).reshape(n, seeds * c, h, w)
        z = tf.conv2d(xs, p[0].reshape(seeds * feats, c, 3, 3), p[1].reshape(-1), groups=seeds)
        z = torch.relu(z).reshape(n, seeds, -1).transpose(0, 1)
        z = torch.relu(torch.baddbmm(p[3].unsqueeze(1), z, p[2].transpose(1, 2)))
        return torch.baddbmm(p[5].unsqueeze(1), z, p[4].transpose(1, 2))

    def torch_grouped() -> None:
        with torch.no_grad():
            grouped(t_tg, x_tg)
        torch.autograd.grad(grouped(t_on, x_on), t_on, g2_t)

    detached = [t.detach() for t in t_on]
    v_grad = torch.func.vmap(torch.func.grad(lambda *a: (one(list(a[:6]), a[6]) * a[7]).sum(), argnums=tuple(range(6))))
    v_fwd = torch.func.vmap(lambda *a: one(list(a[:6]), a[6]))

    def torch_vmap() -> None:
        v_fwd(*t_tg, x_tg)
        v_grad(*detached, x_on, g2_t)

    def timed(f) -> tuple[float, float]:
        for _ in range(5):
            f()
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            f()
            times.append(time.perf_counter() - t0)
        return min(times) * 1e3, float(np.median(times)) * 1e3

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    print(
        f"{cpu}; torch {torch.__version__}, 1 thread; S={seeds} B={batch} C={channels} A={n_actions}; ms, best/median"
    )
    results = {}
    for name, f in [
        ("convnet update", ours_update),
        ("torch per-seed loop", torch_loop),
        ("torch grouped conv + baddbmm", torch_grouped),
        ("torch vmap", torch_vmap),
        ("convnet act (S x 1 row)", ours_act),
    ]:
        results[name] = timed(f)
        print(f"  {name:30s} {results[name][0]:8.3f} {results[name][1]:8.3f}")
    ours = results["convnet update"]
    for name in ("torch per-seed loop", "torch grouped conv + baddbmm", "torch vmap"):
        theirs = results[name]
        print(f"  {name} / convnet: {theirs[0] / ours[0]:.2f}x best, {theirs[1] / ours[1]:.2f}x median")


if __name__ == "__main__":
    _benchmark()
