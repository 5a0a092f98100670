"""``LaBERReplayBuffer`` and ``PERLaBERReplayBuffer`` against the real Stable-Baselines3 and the suite's own rules."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3 import DQN  # noqa: E402

from perdpp import samplers  # noqa: E402
from perdpp.integrations.sb3 import (  # noqa: E402
    PERDQN,
    LaBERReplayBuffer,
    PERLaBERReplayBuffer,
    PERReplayBuffer,
    PrioritizedReplayBufferSamples,
)

D = 3
OBS = spaces.Box(-np.inf, np.inf, shape=(D,), dtype=np.float32)
ACT = spaces.Discrete(4)
BUFFERS = [pytest.param(LaBERReplayBuffer, id="laber"), pytest.param(PERLaBERReplayBuffer, id="per_laber")]


def _transitions(n: int, seed: int = 1) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, D)).astype(np.float32)
    return obs, rng.integers(0, 4, n), rng.normal(size=n).astype(np.float32), obs + 0.5, rng.random(n) < 0.1


def _fill(buf, transitions: tuple[np.ndarray, ...]) -> None:
    """One SB3 ``add`` per transition (n_envs = 1), so slot t holds transition t (mod the capacity)."""
    obs, act, rew, nobs, term = transitions
    for t in range(obs.shape[0]):
        buf.add(obs[t : t + 1], nobs[t : t + 1], act[t : t + 1, None], rew[t : t + 1], term[t : t + 1], [{}])


def _td_of_samples(s: PrioritizedReplayBufferSamples) -> np.ndarray:
    """A fixed |TD| of the gathered candidates: |reward| + |obs[0]| / 4 (float32 inputs, float64 out)."""
    return np.abs(s.rewards[:, 0].numpy().astype(np.float64)) + np.abs(s.observations[:, 0].numpy()) / 4


def _td_of_batch(b: samplers.Batch) -> np.ndarray:
    return np.abs(b.rewards.astype(np.float64)) + np.abs(b.obs[:, 0]) / 4


def _small_dqn(buffer_cls, cls=PERDQN, **kw):
    args = dict(
        learning_starts=64,
        batch_size=16,
        train_freq=1,
        target_update_interval=100,
        seed=0,
        device="cpu",
        policy_kwargs=dict(net_arch=[32, 32]),
        replay_buffer_class=buffer_cls,
    )
    args.update(kw)
    return cls("MlpPolicy", "CartPole-v1", **args)


@pytest.mark.parametrize("params", [{}, {"candidate_multiple": 2, "eps": 0.01}])
@pytest.mark.parametrize("buffer_cls", BUFFERS)
def test_draws_equal_the_suites_own_sampler(buffer_cls, params: dict) -> None:
    """Fed the same transitions (the ring wrapped) and seed, the SB3 buffer draws the suite's slots and weights."""
    cap = 120
    buf = buffer_cls(cap, OBS, ACT, device="cpu", seed=6, **params)
    own = samplers.make(buffer_cls.rule, cap, D, seed=6, **params)
    obs, act, rew, nobs, term = data = _transitions(170)
    _fill(buf, data)
    own.add(obs, act, rew, nobs, term)
    buf.set_td_fn(_td_of_samples)
    above_one = False
    for _ in range(6):
        s = buf.sample(16)
        b = own.sample(16, td_fn=_td_of_batch)
        np.testing.assert_array_equal(s.indices, b.indices)
        w = s.weights[:, 0].numpy()
        assert np.array_equal(w.view(np.uint32), b.weights.view(np.uint32))
        np.testing.assert_array_equal(s.rewards[:, 0].numpy(), b.rewards)
        above_one |= bool(w.max() > 1.0)
        td = np.abs(b.rewards[::-1]).astype(np.float64)
        assert buf.update_priorities(s.indices, td) == own.update_priorities(b, td)
    assert above_one  # LaBER's weights pass through unclipped
    if buffer_cls is PERLaBERReplayBuffer:
        np.testing.assert_array_equal(buf.priorities(np.arange(cap)), own.sampler.priorities(np.arange(cap)[None])[0])


@pytest.mark.parametrize("buffer_cls", BUFFERS)
def test_perdqn_learns_cartpole_briefly(buffer_cls) -> None:
    torch.set_num_threads(1)
    model = _small_dqn(buffer_cls)
    model.learn(200)
    buf = model.replay_buffer
    assert isinstance(buf, buffer_cls) and isinstance(buf, PERReplayBuffer)
    assert model._n_updates > 0 and buf.index_sampler.samples == model._n_updates
    assert np.isfinite(model.logger.name_to_value["train/loss"])
    if buffer_cls is PERLaBERReplayBuffer:
        assert buf.index_sampler.refreshed == model._n_updates * 4 * 16  # K = 4 B candidates scored each time
        assert np.unique(buf.priorities(np.arange(buf.size()))).size > 50
    else:
        with pytest.raises(ValueError, match="keeps no priorities"):
            buf.priorities(np.arange(4))


@pytest.mark.parametrize("buffer_cls", BUFFERS)
def test_weights_above_one_enter_the_loss_unclipped(buffer_cls) -> None:
    """The loss PERDQN logs is mean(w * huber) with LaBER's weights as drawn, some of them above 1."""
    torch.set_num_threads(1)
    model = _small_dqn(buffer_cls, learning_starts=1000)
    model.learn(300)  # fills the buffer, no training yet
    buf = model.replay_buffer
    state = buf.index_sampler.state_dict()
    for _ in range(20):  # a batch with a weight above 1 (almost every batch has one)
        data = buf.sample(16)
        if data.weights.max() > 1.0:
            break
        state = buf.index_sampler.state_dict()
    assert data.weights.max() > 1.0
    current, target = model._q_and_target(data)
    expect = (data.weights * torch.nn.functional.smooth_l1_loss(current, target, reduction="none")).mean().item()
    buf.index_sampler.load_state_dict(state)  # train() draws the same batch again
    model.train(gradient_steps=1, batch_size=16)
    assert model.logger.name_to_value["train/loss"] == pytest.approx(expect, rel=1e-6)


@pytest.mark.parametrize("buffer_cls", BUFFERS)
def test_save_and_load_continue_identically(buffer_cls, tmp_path) -> None:
    torch.set_num_threads(1)
    model = _small_dqn(buffer_cls)
    model.learn(150)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    loaded = PERDQN.load(tmp_path / "model", env=gym.make("CartPole-v1"), device="cpu")
    loaded.load_replay_buffer(tmp_path / "buffer")
    a, b = model.replay_buffer, loaded.replay_buffer
    assert isinstance(b, buffer_cls)
    assert b.td_fn is not None and b.td_fn.__self__ is loaded  # re-attached to the loaded model
    assert b.index_sampler.stats() == a.index_sampler.stats()
    a.set_td_fn(_td_of_samples)
    b.set_td_fn(_td_of_samples)
    for _ in range(3):
        sa, sb = a.sample(16), b.sample(16)
        np.testing.assert_array_equal(sa.indices, sb.indices)
        torch.testing.assert_close(sa.weights, sb.weights, rtol=0, atol=0)
    b.set_td_fn(loaded.td_errors)
    loaded.learn(50, reset_num_timesteps=False)
    assert loaded._n_updates > model._n_updates


@pytest.mark.parametrize("buffer_cls", BUFFERS)
def test_missing_td_function_is_one_clear_error(buffer_cls) -> None:
    buf = buffer_cls(50, OBS, ACT, device="cpu", seed=0)
    _fill(buf, _transitions(10))
    name = buffer_cls.__name__
    with pytest.raises(ValueError, match=rf"^{name} needs a TD function for its candidates: .*PERDQN.*set_td_fn"):
        buf.sample(4)
    # Plain SB3 DQN attaches none.
    model = _small_dqn(buffer_cls, cls=DQN, learning_starts=32)
    with pytest.raises(ValueError, match=rf"{name} needs a TD function"):
        model.learn(100)
    with pytest.raises(ValueError, match="unknown parameter.*'alpha'.*sampler 'laber'"):
        LaBERReplayBuffer(10, OBS, ACT, alpha=0.6)
