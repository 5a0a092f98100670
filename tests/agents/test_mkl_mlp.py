"""The direct MKL passes against agents.qnet (torch), bit for bit, in this process; and the learner's check."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perdpp import agents
from perdpp.agents import learner as learner_mod
from perdpp.agents import mkl_mlp, qnet
from perdpp.agents.config import AgentConfig

pytestmark = pytest.mark.skipif(not mkl_mlp.available(), reason="torch without MKL: the learner uses agents.qnet")
SETTINGS = settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])


def _net(seeds: int, obs_dim: int, hidden: tuple[int, ...], n_actions: int) -> tuple[list, np.ndarray, list]:
    shapes = qnet.param_shapes(obs_dim, hidden, n_actions)
    flat = qnet.init_flat(list(range(seeds)), obs_dim, hidden, n_actions)
    return shapes, flat, qnet.views(flat, shapes)


@SETTINGS
@given(st.integers(1, 12), st.sampled_from([1, 2, 5, 32, 64, 128]),
       st.sampled_from([(64, 64), (64,), (32, 48), (16, 16, 16)]), st.sampled_from([10, 4, 25]),
       st.integers(0, 2**31 - 1), st.booleans())
def test_forward_and_backward_equal_qnet(seeds: int, rows: int, hidden: tuple[int, ...], obs_dim: int, seed: int,
                                         zeros: bool) -> None:
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    shapes, flat, params = _net(seeds, obs_dim, hidden, 8)
    eng = mkl_mlp.MklMlp(shapes, seeds)
    if not eng.handles(rows):
        return
    x = torch.randn(seeds, rows, obs_dim)
    if zeros:  # dead ReLUs and exact zeros: the masks and -0.0
        x[x < 0.3] = 0.0
    q, acts = eng.forward(flat.numpy(), x.numpy())
    ref_q, ref_acts = qnet.forward(params, x)
    assert torch.equal(q, ref_q)
    for a, b in zip(acts, ref_acts):
        assert torch.equal(a, b)
    grad_q = torch.randn(seeds, rows, 8) * (torch.rand(seeds, rows, 8) < 0.2)  # sparse, as a TD gradient
    grads = qnet.backward(params, ref_acts, grad_q)
    got = np.full_like(flat.numpy(), np.nan)
    eng.backward(flat.numpy(), [a.numpy() for a in ref_acts], grad_q.numpy(), got)
    for (w_off, b_off, fan_in, fan_out), (dw, db) in zip(mkl_mlp.layout_of(shapes), zip(grads[0::2], grads[1::2])):
        got_w = got[:, w_off:w_off + fan_in * fan_out].reshape(seeds, fan_in, fan_out)
        np.testing.assert_array_equal(got_w.view(np.int32), dw.numpy().view(np.int32))
        np.testing.assert_array_equal(got[:, b_off:b_off + fan_out].reshape(seeds, 1, fan_out).view(np.int32),
                                      db.numpy().view(np.int32))


def test_strided_nets_of_the_learner_equal_qnet() -> None:
    """The learner's online, target and joint views (rows of one [2, S, n] buffer)."""
    lrn = learner_mod.Learner(AgentConfig(), [0, 1, 2], 10, 8)
    x = torch.randn(6, 32, 10)
    for params, xs in ((lrn.params, x[:3]), (lrn.target, x[3:]), (lrn.joint, x)):
        q, acts = lrn._engine.forward(lrn._flat_np[id(params)], np.ascontiguousarray(xs.numpy()))
        assert torch.equal(q, qnet.forward(params, xs)[0])


def test_small_products_are_left_to_torch() -> None:
    eng = mkl_mlp.MklMlp(qnet.param_shapes(2, (4,), 2), 1)
    assert not eng.handles(1)  # 1 * 2 * 4 < 400: torch's own loop, which MKL does not reproduce
    assert mkl_mlp.MklMlp(qnet.param_shapes(10, (64, 64), 8), 1).handles(1)
    assert not mkl_mlp.MklMlp(qnet.param_shapes(10, (64, 1), 8), 1).handles(100)  # a single column: torch's sum


def test_outputs_are_cache_line_aligned() -> None:
    shapes, flat, _ = _net(3, 10, (64, 64), 8)
    x = np.random.default_rng(0).standard_normal((3, 7, 10)).astype(np.float32)
    q, acts = mkl_mlp.MklMlp(shapes, 3).forward(flat.numpy(), x)
    for t in (q, *acts[1:]):
        assert t.data_ptr() % 64 == 0


def test_clip_of_flat_rows_equals_the_per_layer_kernel() -> None:
    rng = np.random.default_rng(1)
    grads = tuple(rng.standard_normal((4, r, c)).astype(np.float32) * 3 for r, c in qnet.param_shapes(10, (64, 64), 8))
    for max_norm in (0.0, 0.05, 1.0, 1e6):
        ref = np.empty((4, sum(g.shape[1] * g.shape[2] for g in grads)), np.float32)
        learner_mod._flatten_clip_kernel(grads, max_norm, ref)
        flat = np.empty_like(ref)
        learner_mod._flatten_clip_in_order(grads, 0.0, flat)
        learner_mod._clip_rows_kernel(flat, max_norm)
        np.testing.assert_array_equal(flat.view(np.int32), ref.view(np.int32))


def _learners(monkeypatch: pytest.MonkeyPatch) -> list:
    made: list = []
    init = learner_mod.Learner.__init__

    def record(self, *args, **kwargs):
        init(self, *args, **kwargs)
        made.append(self)

    monkeypatch.setattr(learner_mod.Learner, "__init__", record)
    return made


def _short(agent: str, sampler: str, **extra: object):
    cfg = agents.build(agent, sampler, overrides={"env.map": "map1", "train.epochs": 1, "train.epoch_steps": 400,
                                                 "agent.learning_starts": 300, **extra})
    return agents.train(cfg, [0, 1])


@pytest.mark.parametrize("agent, sampler, extra", [("dqn", "uniform", {"agent.double": True}),
                                                   ("elastic", "per_dpp", {"agent.max_grad_norm": 0.05})])
def test_training_keeps_the_mkl_passes_and_equals_qnet(monkeypatch: pytest.MonkeyPatch, agent: str, sampler: str,
                                                       extra: dict) -> None:
    made = _learners(monkeypatch)
    fast = _short(agent, sampler, **extra)
    assert made[-1]._engine is not None  # every first pass matched qnet's
    monkeypatch.setattr(mkl_mlp, "available", lambda: False)
    slow = _short(agent, sampler, **extra)
    assert made[-1]._engine is None
    for a, b in zip(fast, slow):
        assert [e["loss"] for e in a.curve] == [e["loss"] for e in b.curve]
        assert a.final_success == b.final_success


def test_a_differing_pass_hands_the_run_to_qnet(monkeypatch: pytest.MonkeyPatch) -> None:
    lrn = learner_mod.Learner(AgentConfig(), [0, 1], 10, 8)
    real = lrn._engine.forward

    def off_by_one_ulp(flat, x):
        q, acts = real(flat, x)
        q.view(torch.int32).add_(1)
        return q, acts

    monkeypatch.setattr(lrn._engine, "forward", off_by_one_ulp)
    obs = torch.randn(2, 1, 10)
    q, _ = lrn.q_values(obs)
    assert lrn._engine is None
    assert torch.equal(q, qnet.forward(lrn.params, obs)[0])
