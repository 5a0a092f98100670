"""The numba Q-network kernels: bit for bit against scalar loops of their documented order, close to torch."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp.agents import mlp, qnet

F = np.float32
ZERO = F(0.0)
HIDDEN = [(4,), (5, 7), (16, 16)]


def bits_equal(a: np.ndarray, b: np.ndarray) -> bool:
    """Same shape and the same float32 bit patterns (so +0 and -0 differ, and NaN payloads count)."""
    a, b = np.ascontiguousarray(a, np.float32), np.ascontiguousarray(b, np.float32)
    return a.shape == b.shape and np.array_equal(a.view(np.uint32), b.view(np.uint32))


def ref_forward(flat: np.ndarray, layout: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Q-values and each layer's input, one float32 op at a time in the module docstring's order."""
    acts, h = [], x
    for layer, (w_off, b_off, fan_in, fan_out) in enumerate(layout):
        acts.append(h)
        out = np.empty(h.shape[:2] + (fan_out,), np.float32)
        for s, i in np.ndindex(h.shape[:2]):
            p, row = flat[s], h[s, i]
            for j in range(fan_out):
                z = p[b_off + j]
                for k in range(fan_in):
                    z = F(z + F(row[k] * p[w_off + k * fan_out + j]))
                if layer < len(layout) - 1:
                    z = z if z > ZERO else ZERO
                out[s, i, j] = z
        h = out
    return h, acts


def ref_backward(flat: np.ndarray, layout: np.ndarray, acts: list[np.ndarray], grad_out: np.ndarray) -> np.ndarray:
    """Every parameter's gradient, summed as the module docstring orders it."""
    grad = np.full_like(flat, np.nan)  # every element must be written
    for s in range(flat.shape[0]):
        p, g = flat[s], grad_out[s]
        for layer in range(len(layout) - 1, -1, -1):
            w_off, b_off, fan_in, fan_out = layout[layer]
            h, batch = acts[layer][s], g.shape[0]
            for j in range(fan_out):
                db = ZERO
                for i in range(batch):
                    db = F(db + g[i, j])
                grad[s, b_off + j] = db
                for k in range(fan_in):
                    dw = ZERO
                    for i in range(batch):
                        if h[i, k] != ZERO:
                            dw = F(dw + F(h[i, k] * g[i, j]))
                    grad[s, w_off + k * fan_out + j] = dw
            if layer == 0:
                break
            gh = np.empty((batch, fan_in), np.float32)
            for i, k in np.ndindex(gh.shape):
                t = ZERO
                for j in range(fan_out):
                    t = F(t + F(g[i, j] * p[w_off + k * fan_out + j]))
                gh[i, k] = ZERO if h[i, k] <= ZERO else t
            g = gh
    return grad


def ref_adam(
    p: np.ndarray,
    m: np.ndarray,
    v: np.ndarray,
    g: np.ndarray,
    t: int,
    lr: float,
    b1: float = 0.9,
    b2: float = 0.999,
    eps: float = 1e-8,
) -> None:
    """Step ``t`` of Adam in place, elementwise, with the float32 constants ``Adam.step`` derives."""
    b1_t, b2_t = 1.0, 1.0
    for _ in range(t):
        b1_t, b2_t = b1_t * b1, b2_t * b2
    fb1, fb2, om1, om2 = F(b1), F(b2), F(1.0 - b1), F(1.0 - b2)
    step, c2, feps = F(lr / (1.0 - b1_t)), F(np.sqrt(1.0 - b2_t)), F(eps)
    for idx in np.ndindex(p.shape):
        gj = g[idx]
        mj = F(F(fb1 * m[idx]) + F(om1 * gj))
        vj = F(F(fb2 * v[idx]) + F(om2 * F(gj * gj)))
        m[idx], v[idx] = mj, vj
        p[idx] = F(p[idx] - F(step * F(mj / F(F(np.sqrt(vj) / c2) + feps))))


def make_case(
    rng: np.random.Generator, obs: int, hidden: tuple[int, ...], actions: int, seeds: int, rows: int
) -> tuple[list[tuple[int, int]], np.ndarray, np.ndarray]:
    """Shapes, random flat parameters (some exactly zero) and observations with zeros of both signs."""
    shapes = qnet.param_shapes(obs, hidden, actions)
    flat = rng.normal(0.0, 0.5, (seeds, sum(r * c for r, c in shapes))).astype(np.float32)
    flat[rng.random(flat.shape) < 0.05] = 0.0
    x = rng.normal(size=(seeds, rows, obs)).astype(np.float32)
    x[rng.random(x.shape) < 0.15] = 0.0  # terms the backward pass leaves out
    x[rng.random(x.shape) < 0.05] = -0.0
    return shapes, flat, x


@settings(deadline=None, max_examples=25)
@given(
    obs=st.integers(3, 10),
    hidden=st.sampled_from(HIDDEN),
    actions=st.integers(2, 8),
    seeds=st.integers(1, 3),
    rows=st.integers(1, 9),
    seed=st.integers(0, 2**32 - 1),
)
def test_forward_and_backward_match_scalar_order(
    obs: int, hidden: tuple[int, ...], actions: int, seeds: int, rows: int, seed: int
) -> None:
    """Q-values, activations and every gradient are the documented float32 chains, bit for bit."""
    rng = np.random.default_rng(seed)
    shapes, flat, x = make_case(rng, obs, hidden, actions, seeds, rows)
    net = mlp.Mlp(shapes)
    (q, acts), (q_ref, acts_ref) = net.forward(flat, x), ref_forward(flat, net.layout, x)
    assert bits_equal(q, q_ref) and len(acts) == len(acts_ref)
    assert all(bits_equal(a, b) for a, b in zip(acts, acts_ref))
    grad_out = rng.normal(size=q.shape).astype(np.float32)
    grad_out[rng.random(grad_out.shape) < 0.3] = 0.0
    grad = np.full_like(flat, 7.0)
    net.backward(flat, acts, grad_out, grad)
    assert bits_equal(grad, ref_backward(flat, net.layout, acts_ref, grad_out))


@settings(deadline=None, max_examples=25)
@given(
    seeds=st.integers(1, 3),
    n=st.integers(1, 40),
    steps=st.integers(1, 4),
    lr=st.sampled_from([1e-3, 0.1]),
    seed=st.integers(0, 2**32 - 1),
)
def test_adam_matches_scalar_order(seeds: int, n: int, steps: int, lr: float, seed: int) -> None:
    """Parameters and both moments after each step are the documented float32 update, bit for bit."""
    rng = np.random.default_rng(seed)
    flat = rng.normal(size=(seeds, n)).astype(np.float32)
    p, m, v = flat.copy(), np.zeros_like(flat), np.zeros_like(flat)
    opt = mlp.Adam(flat, lr)
    for t in range(1, steps + 1):
        g = (rng.normal(size=flat.shape) * rng.choice([1e-6, 1.0, 1e3])).astype(np.float32)
        g[rng.random(g.shape) < 0.2] = 0.0
        opt.step(g)
        ref_adam(p, m, v, g, t, lr)
        assert bits_equal(opt.flat, p) and bits_equal(opt.m, m) and bits_equal(opt.v, v)


@settings(deadline=None, max_examples=25)
@given(rows=st.integers(1, 40), hidden=st.sampled_from(HIDDEN), seed=st.integers(0, 2**32 - 1))
def test_forward_rows_are_independent(rows: int, hidden: tuple[int, ...], seed: int) -> None:
    """Any subset of rows, in any order, gives exactly those rows of the full pass."""
    rng = np.random.default_rng(seed)
    shapes, flat, x = make_case(rng, 6, hidden, 5, 2, rows)
    net = mlp.Mlp(shapes)
    full, _ = net.forward(flat, x)
    idx = rng.permutation(rows)[: rng.integers(1, rows + 1)]
    part, _ = net.forward(flat, x[:, idx])
    assert bits_equal(part, full[:, idx])


def torch_setup(
    seeds: tuple[int, ...] = (1, 2, 3),
    obs: int = 10,
    hidden: tuple[int, ...] = (64, 64),
    actions: int = 8,
    rows: int = 32,
) -> tuple[list[tuple[int, int]], torch.Tensor, torch.Tensor]:
    """A torch-initialised network group and random observations."""
    shapes = qnet.param_shapes(obs, hidden, actions)
    flat = qnet.init_flat(list(seeds), obs, hidden, actions)
    x = torch.randn(len(seeds), rows, obs, generator=torch.Generator().manual_seed(5))
    return shapes, flat, x


def test_forward_and_backward_close_to_torch() -> None:
    """Within float32 rounding of ``qnet``'s baddbmm forward and bmm backward, on a DQN-like sparse dLoss/dQ."""
    shapes, flat, x = torch_setup()
    params = qnet.views(flat, shapes)
    q_t, acts_t = qnet.forward(params, x)
    net = mlp.Mlp(shapes)
    q, acts = net.forward(flat.numpy(), x.numpy())
    for a, a_t in zip([q, *acts], [q_t, *acts_t]):
        np.testing.assert_allclose(a, a_t.numpy(), rtol=1e-5, atol=1e-6)
    rng = np.random.default_rng(0)
    grad_out = np.zeros(q.shape, np.float32)
    s_idx, i_idx = np.indices(q.shape[:2])
    grad_out[s_idx, i_idx, rng.integers(0, q.shape[2], q.shape[:2])] = rng.normal(size=q.shape[:2])
    grads_t = qnet.backward(params, acts_t, torch.from_numpy(grad_out))
    grad = np.empty_like(flat.numpy())
    net.backward(flat.numpy(), acts, grad_out, grad)
    np.testing.assert_allclose(grad, mlp.flatten(grads_t), rtol=1e-5, atol=1e-6)


def test_adam_close_to_torch_flat_adam() -> None:
    """A few steps track ``qnet.FlatAdam``'s unfused tensor-op update within float32 rounding."""
    _, flat_t, _ = torch_setup()
    flat = flat_t.numpy().copy()
    ours, theirs = mlp.Adam(flat, 1e-3), qnet.FlatAdam(flat_t.clone(), 1e-3, fused=False)
    gen = torch.Generator().manual_seed(9)
    for _ in range(5):
        g = torch.randn(flat_t.shape, generator=gen)
        ours.step(g.numpy())
        theirs.step(g)
        for a, b in ((ours.flat, theirs.flat), (ours.m, theirs.m), (ours.v, theirs.v)):
            np.testing.assert_allclose(a, b.numpy(), rtol=1e-5, atol=1e-6)


def test_forward_params_and_layout() -> None:
    """Per-layer tensors give the flat buffer's forward pass bit for bit; the layout tiles ``param_shapes``."""
    shapes, flat, x = torch_setup(hidden=(5, 7), rows=9)
    q, acts = mlp.Mlp(shapes).forward(flat.numpy(), x.numpy())
    q_p, acts_p = mlp.forward_params(qnet.views(flat, shapes), x.numpy())
    assert bits_equal(q_p, q) and all(bits_equal(a, b) for a, b in zip(acts_p, acts))
    layout = mlp.layout_of(shapes)
    off = 0
    for (w_off, b_off, fan_in, fan_out), (w_shape, b_shape) in zip(layout, zip(shapes[::2], shapes[1::2])):
        assert (w_off, b_off, fan_in, fan_out) == (off, off + w_shape[0] * w_shape[1], *w_shape)
        assert b_shape == (1, fan_out)
        off = b_off + fan_out
    assert off == flat.shape[1]


def test_nan_input_propagates() -> None:
    """A NaN observation makes its own row's Q-values NaN and leaves the other rows finite."""
    shapes, flat, x = torch_setup(rows=4)
    x = x.numpy().copy()
    x[1, 2, 3] = np.nan
    q, _ = mlp.Mlp(shapes).forward(flat.numpy(), x)
    assert np.isnan(q[1, 2]).all()
    q[1, 2] = 0.0
    assert np.isfinite(q).all()
