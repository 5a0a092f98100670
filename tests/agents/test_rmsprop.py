"""RMSProp's kernel against torch.optim.RMSprop and against its documented order, and its wiring in the learner."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from perdpp.agents.config import build
from perdpp.agents.explore import Exploration
from perdpp.agents.loop import train_group
from perdpp.agents.rmsprop import RMSprop


def _grads(steps: int, shape: tuple[int, int], seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.normal(scale=rng.uniform(0.01, 3.0), size=shape).astype(np.float32) for _ in range(steps)]


@pytest.mark.parametrize("centered", [False, True])
@pytest.mark.parametrize("alpha,eps", [(0.99, 1e-8), (0.95, 0.01)])
def test_matches_torch_within_float32_rounding(centered: bool, alpha: float, eps: float) -> None:
    p0 = np.random.default_rng(1).normal(size=(3, 50)).astype(np.float32)
    ours = p0.copy()
    opt = RMSprop(ours, 2.5e-4, alpha=alpha, eps=eps, centered=centered)
    theirs = torch.nn.Parameter(torch.from_numpy(p0.copy()))
    ref = torch.optim.RMSprop([theirs], lr=2.5e-4, alpha=alpha, eps=eps, centered=centered)
    for g in _grads(30, p0.shape, 2):
        opt.step(g)
        theirs.grad = torch.from_numpy(g.copy())
        ref.step()
    np.testing.assert_allclose(ours, theirs.detach().numpy(), rtol=2e-6, atol=1e-7)
    assert opt.t == 30


def _loops(p: np.ndarray, grads: list[np.ndarray], lr: float, alpha: float, eps: float, centered: bool) -> np.ndarray:
    """The module docstring's order, element by element in numpy float32 scalars."""
    f = np.float32
    p = p.copy()
    sq = np.zeros_like(p)
    ga = np.zeros_like(p)
    a, oma, lr32, eps32 = f(alpha), f(1.0 - alpha), f(lr), f(eps)
    for g in grads:
        for idx in np.ndindex(p.shape):
            gj = g[idx]
            sq[idx] = a * sq[idx] + oma * (gj * gj)
            if centered:
                ga[idx] = a * ga[idx] + oma * gj
                var = sq[idx] - ga[idx] * ga[idx]
                d = np.sqrt(var if var > f(0) else f(0)) + eps32
            else:
                d = np.sqrt(sq[idx]) + eps32
            p[idx] = p[idx] - lr32 * (gj / d)
    return p


@pytest.mark.parametrize("centered", [False, True])
def test_bit_for_bit_the_documented_order(centered: bool) -> None:
    p0 = np.random.default_rng(3).normal(size=(2, 17)).astype(np.float32)
    grads = _grads(8, p0.shape, 4)
    ours = p0.copy()
    opt = RMSprop(ours, 1e-3, alpha=0.95, eps=0.01, centered=centered)
    for g in grads:
        opt.step(g)
    assert np.array_equal(ours, _loops(p0, grads, 1e-3, 0.95, 0.01, centered))


def test_a_constant_gradient_stays_finite_when_centred() -> None:
    ours = np.zeros((1, 64), np.float32)
    opt = RMSprop(ours, 1e-3, alpha=0.95, eps=1e-8, centered=True)
    g = np.full((1, 64), 0.3, np.float32)  # variance zero: sq - ga^2 may round below 0
    for _ in range(200):
        opt.step(g)
    assert np.isfinite(ours).all()


def test_rows_are_separate_seeds() -> None:
    p0 = np.random.default_rng(5).normal(size=(3, 20)).astype(np.float32)
    grads = _grads(5, p0.shape, 6)
    together = p0.copy()
    opt = RMSprop(together, 1e-3, centered=True)
    for g in grads:
        opt.step(g)
    alone = p0[1:2].copy()
    opt1 = RMSprop(alone, 1e-3, centered=True)
    for g in grads:
        opt1.step(np.ascontiguousarray(g[1:2]))
    assert np.array_equal(together[1:2], alone)


def test_the_learner_trains_with_rmsprop_and_its_keys_reach_the_hash() -> None:
    base = {
        "env.kind": "gym",
        "env.map": "CartPole-v1",
        "train.epochs": 1,
        "train.epoch_steps": 150,
        "agent.learning_starts": 40,
        "agent.batch_size": 16,
        "agent.hidden": "16",
        "sampler.capacity": 300,
    }
    adam = build("dqn", "uniform", base)
    rms = build("dqn", "uniform", {**base, "agent.optimizer": "rmsprop", "agent.rmsprop_centered": True})
    (a,) = train_group(adam, [0]).results
    (r,) = train_group(rms, [0]).results
    assert r.config_hash != a.config_hash and r.updates == a.updates
    assert r.curve[-1]["loss"] != a.curve[-1]["loss"]
    assert np.isfinite(r.curve[-1]["loss"])


def test_epsilon_holds_until_its_decay_start() -> None:
    ex = Exploration([0], 1, 100, 1.0, 0.1, 1000, 4, decay_start=500)
    assert [ex.epsilon(t) for t in (0, 499, 500)] == [1.0, 1.0, 1.0]
    assert ex.epsilon(1000) == pytest.approx(0.55) and ex.epsilon(1500) == pytest.approx(0.1)
    assert ex.epsilon(10**6) == pytest.approx(0.1)
    plain = Exploration([0], 1, 100, 1.0, 0.1, 1000, 4)
    assert [plain.epsilon(t) for t in (0, 500, 1000)] == [1.0, pytest.approx(0.55), pytest.approx(0.1)]
