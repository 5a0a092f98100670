"""Rank-based PER over slot indices and inside the real Stable-Baselines3 and TorchRL, against the suite's own."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
pytest.importorskip("torchrl")

from gymnasium import spaces  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer  # noqa: E402

from perdpp import samplers  # noqa: E402
from perdpp.integrations.sb3 import PERDQN, PERRankReplayBuffer, PERReplayBuffer  # noqa: E402
from perdpp.integrations.torchrl import PERRankSampler  # noqa: E402
from perdpp.samplers import PERRankIndexSampler  # noqa: E402
from perdpp.samplers.registry import build_params  # noqa: E402

D = 3
OBS = spaces.Box(-np.inf, np.inf, shape=(D,), dtype=np.float32)
ACT = spaces.Discrete(4)
PARAMS = [{}, {"alpha": 0.7, "beta0": 0.5, "weight_norm": "batch"}]


def _transitions(n: int, seed: int = 1) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, D)).astype(np.float32)
    return obs, rng.integers(0, 4, n), rng.normal(size=n).astype(np.float32), obs + 0.5, rng.random(n) < 0.1


@pytest.mark.parametrize("params", PARAMS)
def test_index_sampler_draws_what_per_rank_draws(params: dict) -> None:
    """Same transitions (the ring wrapped), same seed, same updates: the same slots, weights and order."""
    cap = 90
    own = samplers.make("per_rank", cap, D, seed=4, **params)
    idx = PERRankIndexSampler(cap, build_params("per_rank", params), np.random.default_rng(4))
    obs, act, rew, nobs, term = _transitions(130)
    for t in range(130):  # one add per transition, as an adapter sees them
        own.add(obs[t], int(act[t]), float(rew[t]), nobs[t], bool(term[t]))
        idx.add(np.array([t % cap]))
    rng = np.random.default_rng(0)
    for _ in range(8):
        b = own.sample(16)
        slots, w = idx.sample(16)
        np.testing.assert_array_equal(slots, b.indices)
        assert np.array_equal(w.view(np.uint32), b.weights.view(np.uint32))
        td = rng.exponential(size=16)
        assert idx.update(slots, td) == own.update_priorities(b.indices, td)
        np.testing.assert_array_equal(idx.order[0, : len(idx)], own.sampler.sorted_slots())
    with pytest.raises(ValueError, match="td_errors must be finite"):
        idx.update(np.array([0]), np.array([np.nan]))


def test_index_sampler_state_round_trip_continues_identically() -> None:
    params = build_params("per_rank", {})
    a = PERRankIndexSampler(50, params, np.random.default_rng(1))
    a.add(np.arange(40))
    a.update(np.arange(40), np.linspace(0.1, 4.0, 40))
    b = PERRankIndexSampler(50, params, np.random.default_rng(99))
    b.load_state_dict(a.state_dict())
    for _ in range(3):
        (sa, wa), (sb, wb) = a.sample(8), b.sample(8)
        np.testing.assert_array_equal(sa, sb)
        np.testing.assert_array_equal(wa, wb)
    with pytest.raises(ValueError, match="empty buffer"):
        PERRankIndexSampler(5, params, np.random.default_rng(0)).sample(2)


def test_sb3_buffer_draws_the_suites_slots_and_perdqn_trains_from_it() -> None:
    cap = 60
    buf = PERRankReplayBuffer(cap, OBS, ACT, device="cpu", seed=6)
    own = samplers.make("per_rank", cap, D, seed=6)
    obs, act, rew, nobs, term = _transitions(80)
    for t in range(80):
        buf.add(obs[t : t + 1], nobs[t : t + 1], act[t : t + 1, None], rew[t : t + 1], term[t : t + 1], [{}])
        own.add(obs[t], int(act[t]), float(rew[t]), nobs[t], bool(term[t]))
    s, b = buf.sample(16), own.sample(16)
    np.testing.assert_array_equal(s.indices, b.indices)
    np.testing.assert_array_equal(s.weights[:, 0].numpy(), b.weights)
    np.testing.assert_array_equal(s.rewards[:, 0].numpy(), b.rewards)
    torch.set_num_threads(1)
    model = PERDQN(
        "MlpPolicy",
        "CartPole-v1",
        replay_buffer_class=PERRankReplayBuffer,
        replay_buffer_kwargs={"alpha": 0.7, "beta0": 0.5},
        learning_starts=64,
        batch_size=16,
        seed=0,
        device="cpu",
        policy_kwargs=dict(net_arch=[32, 32]),
    )
    model.learn(200)
    rb = model.replay_buffer
    assert isinstance(rb, PERReplayBuffer) and rb.params.alpha == 0.7
    assert model._n_updates > 0 and rb.index_sampler.samples == model._n_updates
    assert np.unique(rb.priorities(np.arange(rb.size()))).size > 20  # |TD| keys written back
    assert np.isfinite(model.logger.name_to_value["train/loss"])
    assert isinstance(gym.make("CartPole-v1").action_space, spaces.Discrete)


def test_torchrl_sampler_samples_updates_and_restores() -> None:
    sampler = PERRankSampler(64, seed=3, beta0=0.5, beta_steps=10)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(64), sampler=sampler, batch_size=8)
    n = 40
    rb.extend(TensorDict({"observation": torch.randn(n, 4), "id": torch.arange(n)}, batch_size=[n]))
    rb.update_priority(torch.arange(n), torch.linspace(0.1, 5.0, n))
    batch = rb.sample()
    ranks = np.argsort(np.argsort(-np.linspace(0.1, 5.0, n), kind="stable"), kind="stable") + 1
    want = (ranks[batch["index"].numpy()] / n) ** (0.6 * 0.5)
    np.testing.assert_allclose(batch["priority_weight"].numpy(), want, rtol=1e-6)
    assert sampler.default_priority == pytest.approx(5.0)
    copy = PERRankSampler(64, seed=0, beta0=0.5, beta_steps=10)
    copy.load_state_dict(sampler.state_dict())
    a, _ = sampler.sample(rb.storage, 8)
    b, _ = copy.sample(rb.storage, 8)
    assert torch.equal(a, b)
