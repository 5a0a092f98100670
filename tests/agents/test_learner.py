"""The batched Q-network, its hand-written backward, Adam, TD targets and the IS-weighted loss."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from perdpp.agents import qnet
from perdpp.agents.config import AgentConfig
from perdpp.agents.learner import Learner, _clip_rows_kernel, loss_and_grad, td_targets


def _autograd_grads(params: list[torch.Tensor], x: torch.Tensor, grad_q: torch.Tensor) -> list[torch.Tensor]:
    leaves = [p.clone().requires_grad_(True) for p in params]
    with torch.enable_grad():
        q, _ = qnet.forward(leaves, x)
        (q * grad_q).sum().backward()
    return [p.grad for p in leaves]


@pytest.mark.parametrize("hidden", [(64, 64), (16,), (8, 8, 8)])
def test_backward_matches_autograd(hidden: tuple[int, ...]) -> None:
    shapes = qnet.param_shapes(10, hidden, 8)
    params = qnet.views(qnet.init_flat([0, 1, 2], 10, hidden, 8), shapes)
    x = torch.randn(3, 32, 10)
    grad_q = torch.randn(3, 32, 8)
    with torch.no_grad():
        _, acts = qnet.forward(params, x)
        ours = qnet.backward(params, acts, grad_q)
    for a, b in zip(ours, _autograd_grads(params, x, grad_q)):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_init_depends_on_seed_only() -> None:
    a = qnet.init_flat([5, 7], 10, (64, 64), 8)
    b = qnet.init_flat([7], 10, (64, 64), 8)
    assert torch.equal(a[1], b[0]) and not torch.equal(a[0], a[1])
    bound = 1 / np.sqrt(10)
    w1 = qnet.views(a, qnet.param_shapes(10, (64, 64), 8))[0]
    assert float(w1.abs().max()) <= bound


@pytest.mark.parametrize("fused", [True, False])
def test_flat_adam_equals_torch_adam_per_seed(fused: bool) -> None:
    torch.manual_seed(0)
    flat = torch.randn(3, 50)
    ref = [torch.nn.Parameter(flat[s].clone()) for s in range(3)]
    opts = [torch.optim.Adam([p], lr=1e-2, eps=1e-8) for p in ref]
    ours = qnet.FlatAdam(flat, lr=1e-2, eps=1e-8, fused=fused)
    for _ in range(20):
        g = torch.randn(3, 50)
        ours.step(g)
        for s in range(3):
            ref[s].grad = g[s].clone()
            opts[s].step()
    for s in range(3):
        torch.testing.assert_close(flat[s], ref[s].detach(), rtol=1e-5, atol=1e-6)


def test_nstep_target_on_hand_built_batch() -> None:
    # S=1, B=4; Q_target(s') rows have max 2.0, 1.0, 5.0, 3.0.
    q_next = torch.tensor([[[0.5, 2.0], [1.0, -1.0], [5.0, 0.0], [3.0, 3.0]]])
    rewards = torch.tensor([[1.0, 2.0, 3.0, -1.0]])
    steps = torch.tensor([[1, 3, 2, 5]], dtype=torch.int32)
    terminated = torch.tensor([[False, False, True, False]])
    gamma = 0.9
    y = td_targets(q_next, rewards, steps, terminated, gamma)
    expected = torch.tensor([[1.0 + 0.9 * 2.0, 2.0 + 0.9**3 * 1.0, 3.0, -1.0 + 0.9**5 * 3.0]])
    torch.testing.assert_close(y, expected)
    table = torch.pow(torch.tensor(gamma, dtype=torch.float64), torch.arange(10)).float()
    torch.testing.assert_close(td_targets(q_next, rewards, steps, terminated, table), expected)
    # Double DQN: the online net picks the action, the target net values it.
    q_online = torch.tensor([[[1.0, 0.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0]]])
    yd = td_targets(q_next, rewards, steps, terminated, gamma, q_online)
    torch.testing.assert_close(yd, torch.tensor([[1.0 + 0.9 * 0.5, 2.0 + 0.9**3 * -1.0, 3.0, -1.0 + 0.9**5 * 3.0]]))


@pytest.mark.parametrize("kind", ["huber", "mse"])
def test_is_weights_enter_the_loss(kind: str) -> None:
    q = torch.tensor([[0.0, 0.0, 0.0]], requires_grad=True)
    y = torch.tensor([[0.5, 3.0, -2.0]])
    w = torch.tensor([[1.0, 0.5, 0.0]])
    loss, grad = loss_and_grad(q.detach(), y, w, kind)
    fn = torch.nn.functional.huber_loss if kind == "huber" else torch.nn.functional.mse_loss
    ref = (w * fn(q, y, reduction="none")).mean(dim=1)
    ref.sum().backward()
    torch.testing.assert_close(loss, ref.detach())
    torch.testing.assert_close(grad, q.grad)
    assert grad[0, 2] == 0.0  # zero weight, zero gradient


def _batch(S: int, B: int, seed: int = 0) -> SimpleNamespace:
    rng = np.random.default_rng(seed)
    return SimpleNamespace(
        obs=rng.random((S, B, 10), dtype=np.float32),
        next_obs=rng.random((S, B, 10), dtype=np.float32),
        actions=rng.integers(0, 8, (S, B)),
        rewards=rng.normal(size=(S, B)).astype(np.float32),
        steps=rng.integers(1, 4, (S, B)).astype(np.int32),
        terminated=rng.random((S, B)) < 0.2,
        weights=rng.random((S, B), dtype=np.float32),
    )


def test_update_matches_autograd_dqn_step() -> None:
    """One Learner.update equals an autograd + torch.optim.Adam step with the same loss and clipping."""
    cfg = AgentConfig(lr=1e-2, gamma=0.9, max_grad_norm=0.5)
    learner = Learner(cfg, [3], 10, 8)
    batch = _batch(1, 32)
    leaves = [torch.nn.Parameter(p[0].clone()) for p in learner.params]
    opt = torch.optim.Adam(leaves, lr=1e-2)
    with torch.no_grad():
        q_next, _ = qnet.forward(learner.target, torch.from_numpy(batch.next_obs))
        y = td_targets(
            q_next,
            torch.from_numpy(batch.rewards),
            torch.from_numpy(batch.steps),
            torch.from_numpy(batch.terminated),
            0.9,
        )[0]
    q, _ = qnet.forward([p.unsqueeze(0) for p in leaves], torch.from_numpy(batch.obs))
    q_sa = q[0].gather(1, torch.from_numpy(batch.actions[0]).unsqueeze(1)).squeeze(1)
    loss = (torch.from_numpy(batch.weights[0]) * torch.nn.functional.huber_loss(q_sa, y, reduction="none")).mean()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(leaves, 0.5)
    opt.step()
    td = learner.update(batch)
    np.testing.assert_allclose(td[0], (q_sa - y).abs().detach().numpy(), rtol=1e-5, atol=1e-5)
    for ours, ref in zip(learner.params, leaves):
        torch.testing.assert_close(ours[0], ref.detach(), rtol=1e-5, atol=1e-6)


def test_target_copied_every_period() -> None:
    learner = Learner(AgentConfig(target_period=3), [0], 10, 8)
    before = learner.target_flat.clone()
    for i in range(3):
        learner.update(_batch(1, 8, seed=i))
        if i < 2:
            assert torch.equal(learner.target_flat, before)
    assert torch.equal(learner.target_flat, learner.flat)


def test_lockstep_update_bit_identical_to_alone() -> None:
    """Seed 2 updated inside a group of 4 equals seed 2 updated alone, bit for bit."""
    group = Learner(AgentConfig(), [0, 1, 2, 3], 10, 8)
    alone = Learner(AgentConfig(), [2], 10, 8)
    for i in range(20):
        b = _batch(4, 32, seed=i)
        b1 = SimpleNamespace(**{k: v[2:3].copy() for k, v in vars(b).items()})
        td_g, td_a = group.update(b), alone.update(b1)
        assert np.array_equal(td_g[2], td_a[0])
    assert torch.equal(group.flat[2], alone.flat[0])


@pytest.mark.parametrize("double", [False, True])
@pytest.mark.parametrize("kind", ["huber", "mse"])
def test_fused_kernel_matches_torch_reference(double: bool, kind: str) -> None:
    """The numba TD/loss pass equals td_targets + loss_and_grad (the readable torch reference)."""
    from perdpp.agents.learner import _td_loss_kernel

    rng = np.random.default_rng(1)
    S, B, A = 3, 16, 8
    q = rng.normal(size=(S, B, A)).astype(np.float32) * 3
    qn = rng.normal(size=(S, B, A)).astype(np.float32) * 3
    qo = rng.normal(size=(S, B, A)).astype(np.float32)
    b = _batch(S, B, seed=2)
    gpow = (0.9 ** np.arange(10)).astype(np.float32)
    grad_q = np.empty_like(q)
    td = np.empty((S, B), np.float32)
    loss = np.empty(S, np.float32)
    _td_loss_kernel(
        q,
        qn,
        qo,
        double,
        b.actions,
        b.rewards,
        b.steps,
        b.terminated,
        b.weights,
        gpow,
        kind == "huber",
        grad_q,
        td,
        loss,
    )
    y = td_targets(
        torch.from_numpy(qn),
        torch.from_numpy(b.rewards),
        torch.from_numpy(b.steps),
        torch.from_numpy(b.terminated),
        0.9,
        torch.from_numpy(qo) if double else None,
    )
    q_sa = torch.from_numpy(q).gather(2, torch.from_numpy(b.actions).unsqueeze(2)).squeeze(2)
    ref_loss, ref_g = loss_and_grad(q_sa, y, torch.from_numpy(b.weights), kind)
    np.testing.assert_allclose(td, (q_sa - y).abs().numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(loss, ref_loss.numpy(), rtol=1e-5, atol=1e-6)
    g_sa = np.take_along_axis(grad_q, b.actions[..., None], axis=2)[..., 0]
    np.testing.assert_allclose(g_sa, ref_g.numpy(), rtol=1e-5, atol=1e-7)
    assert np.count_nonzero(grad_q) <= S * B


_SHAPES = [(10, 64), (1, 64), (64, 64), (1, 64), (64, 8), (1, 8)]


def _flatten_clip_kernel(grads: tuple[np.ndarray, ...], max_norm: float, out: np.ndarray) -> None:
    """Per-layer gradients into the flat ``[S, n]`` rows (the parameters' layout), clipped by the learner's
    kernel (``_clip_rows_kernel``)."""
    out[...] = np.concatenate([g.reshape(g.shape[0], -1) for g in grads], axis=1)
    _clip_rows_kernel(out, max_norm)


@njit
def _flatten_clip_in_order(grads, max_norm, out):  # pragma: no cover - numba
    """Reference: the in-order float64 sum of squares, layer by layer and row by row, always computed."""
    for s in range(out.shape[0]):
        sq = 0.0
        for g in grads:
            for i in range(g.shape[1]):
                for j in range(g.shape[2]):
                    sq += np.float64(g[s, i, j]) * np.float64(g[s, i, j])
        scale = 1.0
        if max_norm > 0.0:
            scale = min(1.0, max_norm / (np.sqrt(sq) + 1e-6))
        k = 0
        for g in grads:
            for i in range(g.shape[1]):
                for j in range(g.shape[2]):
                    out[s, k] = np.float32(g[s, i, j] * scale)
                    k += 1


@settings(deadline=None, max_examples=60)
@given(
    seeds=st.integers(1, 4),
    log_scale=st.floats(-8.0, 2.0),
    max_norm=st.sampled_from([0.0, 1e-7, 0.5, 10.0, np.inf]),
    seed=st.integers(0, 2**31),
    special=st.sampled_from(["none", "nan", "inf", "at_threshold"]),
)
def test_the_clip_kernel_equals_the_in_order_reference_bit_for_bit(seeds, log_scale, max_norm, seed, special) -> None:
    """The vectorised-bound fast path gives the in-order kernel's bits: far below, near and above the clip, and
    with non-finite gradients."""
    rng = np.random.default_rng(seed)
    grads = tuple((rng.normal(size=(seeds, r, c)) * 10.0**log_scale).astype(np.float32) for r, c in _SHAPES)
    if special == "nan":
        grads[2][0, 3, 5] = np.nan
    elif special == "inf":
        grads[4][-1, 0, 0] = np.inf
    elif special == "at_threshold" and np.isfinite(max_norm) and max_norm > 0:
        for s in range(seeds):  # this seed's norm within float32 rounding of max_norm
            norm = np.sqrt(sum(np.sum(g[s].astype(np.float64) ** 2) for g in grads))
            for g in grads:
                g[s] = (g[s].astype(np.float64) * (max_norm / norm)).astype(np.float32)
    n = sum(r * c for r, c in _SHAPES)
    got, want = np.empty((seeds, n), np.float32), np.empty((seeds, n), np.float32)
    _flatten_clip_kernel(grads, float(max_norm), got)
    _flatten_clip_in_order(grads, float(max_norm), want)
    assert np.array_equal(got.view(np.int32), want.view(np.int32))


@pytest.mark.parametrize("double", [False, True])
def test_an_update_from_candidate_rows_equals_a_fresh_forward_pass(double: bool) -> None:
    """PER-DPP's order (TD errors of K candidates, then an update on B of them): taking the update's
    forward pass from the candidates' gives the same networks and TD errors, bit for bit."""
    K, B, S = 128, 32, 3
    reuse, fresh = (
        Learner(AgentConfig(double=double), [0, 1, 2], 10, 8),
        Learner(AgentConfig(double=double), [0, 1, 2], 10, 8, shortcuts=False),
    )
    rng = np.random.default_rng(4)
    for i in range(6):
        cand = _batch(S, K, seed=10 + i)
        rows = np.stack([rng.choice(K, size=B, replace=False) for _ in range(S)])
        chosen = SimpleNamespace(
            **{
                k: np.ascontiguousarray(np.take_along_axis(v, rows.reshape(rows.shape + (1,) * (v.ndim - 2)), axis=1))
                for k, v in vars(cand).items()
            }
        )
        assert np.array_equal(reuse.td_errors(cand), fresh.td_errors(cand))
        assert np.array_equal(reuse.update(chosen, rows), fresh.update(chosen))
    assert torch.equal(reuse.both, fresh.both) and np.array_equal(reuse.last_loss, fresh.last_loss)


def test_candidate_rows_are_ignored_without_a_candidate_pass() -> None:
    learner, ref = Learner(AgentConfig(), [0], 10, 8), Learner(AgentConfig(), [0], 10, 8)
    b = _batch(1, 32, seed=3)
    assert np.array_equal(learner.update(b, np.arange(32)[None]), ref.update(b))
