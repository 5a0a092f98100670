"""The SB3 buffers' n-step returns against SB3's own ``NStepReplayBuffer``; ``PERDQN(n_steps=...)`` trains on
them; samples are ``ReplayBufferSamples``; a buffer smaller than the batch gives whole batches."""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3.common.buffers import NStepReplayBuffer  # noqa: E402
from stable_baselines3.common.type_aliases import ReplayBufferSamples  # noqa: E402

from perdpp.integrations.sb3 import (  # noqa: E402
    PERDQN,
    LaBERReplayBuffer,
    PERDPPReplayBuffer,
    PERLaBERReplayBuffer,
    PERRankReplayBuffer,
    PERReplayBuffer,
)

D = 3
OBS = spaces.Box(-np.inf, np.inf, shape=(D,), dtype=np.float32)
ACT = spaces.Discrete(4)
ALL = [PERReplayBuffer, PERRankReplayBuffer, PERDPPReplayBuffer, LaBERReplayBuffer, PERLaBERReplayBuffer]


def _fill(bufs: list, steps: int, n_envs: int, seed: int = 0) -> None:
    """The same random transitions (with terminations and timeouts) into every buffer."""
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs = rng.normal(size=(n_envs, D)).astype(np.float32)
        nobs = rng.normal(size=(n_envs, D)).astype(np.float32)
        act = rng.integers(0, 4, size=(n_envs, 1))
        rew = rng.normal(size=n_envs).astype(np.float32)
        done = rng.random(n_envs) < 0.15
        infos = [{"TimeLimit.truncated": bool(d and rng.random() < 0.4)} for d in done]
        for b in bufs:
            b.add(obs, nobs, act, rew, done, infos)


@pytest.mark.parametrize("n_envs", [1, 3])
@pytest.mark.parametrize("steps", [4, 40], ids=["not-full", "wrapped"])
@pytest.mark.parametrize("n", [2, 5])
def test_n_step_samples_equal_sb3s_own(n_envs: int, steps: int, n: int) -> None:
    size = 16
    ours = PERReplayBuffer(size, OBS, ACT, n_envs=n_envs, n_steps=n, gamma=0.9, seed=0)
    sb3 = NStepReplayBuffer(size, OBS, ACT, n_envs=n_envs, n_steps=n, gamma=0.9)
    _fill([ours, sb3], steps, n_envs)
    batch = np.arange(sb3.buffer_size if sb3.full else sb3.pos)  # SB3 keeps buffer_size // n_envs positions
    np.random.seed(5)  # SB3 draws the rows' envs from numpy's global generator: draw the same ones here
    theirs = sb3._get_samples(batch)
    np.random.seed(5)
    envs = np.random.randint(0, n_envs, size=batch.shape)
    mine = ours.gather(batch * n_envs + envs, np.ones(batch.size, np.float32))
    for field in ("observations", "actions", "next_observations", "dones", "rewards", "discounts"):
        np.testing.assert_array_equal(getattr(mine, field).numpy(), getattr(theirs, field).numpy(), err_msg=field)


def test_one_step_buffers_give_no_discounts_and_n_step_ones_do() -> None:
    one = PERReplayBuffer(8, OBS, ACT, seed=0)
    three = PERReplayBuffer(8, OBS, ACT, seed=0, n_steps=3)
    _fill([one, three], 6, 1)
    assert one.sample(4).discounts is None
    assert three.sample(4).discounts.shape == (4, 1)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_bad_n_steps_is_one_line(bad: object) -> None:
    with pytest.raises(ValueError, match="n_steps must be an integer >= 1"):
        PERReplayBuffer(8, OBS, ACT, n_steps=bad)


def test_perdqn_passes_its_n_steps_to_the_buffer_without_sb3s_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = PERDQN("MlpPolicy", "CartPole-v1", n_steps=3, gamma=0.95, learning_starts=40, seed=0, verbose=0)
    assert (model.replay_buffer.n_steps, model.replay_buffer.gamma) == (3, 0.95)
    model.learn(120)
    d = model.replay_buffer.sample(16).discounts.reshape(-1).numpy()
    powers = np.array([0.95, 0.95**2, 0.95**3], dtype=np.float32)
    assert np.isclose(d[:, None], powers[None, :]).any(axis=1).all() and np.isclose(d, powers[2]).any()
    with pytest.raises(ValueError, match="replay_buffer_kwargs n_steps=2 differs from the model's n_steps=3"):
        PERDQN("MlpPolicy", "CartPole-v1", n_steps=3, replay_buffer_kwargs={"n_steps": 2})


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_samples_are_sb3s_replay_buffer_samples_with_weights_and_slots(cls: type) -> None:
    buf = cls(32, OBS, ACT, seed=0)
    buf.set_td_fn(lambda s: np.abs(s.rewards.numpy().reshape(-1)) + 0.1)
    _fill([buf], 20, 1)
    s = buf.sample(8)
    assert isinstance(s, ReplayBufferSamples) and len(s) == len(ReplayBufferSamples._fields)
    assert s.weights.shape == (8, 1) and s.indices.shape == (8,)
    t = pickle.loads(pickle.dumps(s))
    np.testing.assert_array_equal(t.indices, s.indices)
    np.testing.assert_array_equal(t.weights.numpy(), s.weights.numpy())


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_a_buffer_holding_fewer_than_the_batch_gives_a_whole_batch(cls: type) -> None:
    buf = cls(32, OBS, ACT, seed=0)
    buf.set_td_fn(lambda s: np.abs(s.rewards.numpy().reshape(-1)) + 0.1)
    _fill([buf], 3, 1)
    s = buf.sample(8)
    assert s.observations.shape == (8, D) and set(s.indices.tolist()) <= {0, 1, 2}
    assert torch.isfinite(s.weights).all() and (s.weights > 0).all()


def test_perdqn_with_per_dpp_trains_from_a_buffer_smaller_than_its_batch() -> None:
    model = PERDQN(
        "MlpPolicy", "CartPole-v1", replay_buffer_class=PERDPPReplayBuffer, learning_starts=4, batch_size=32, seed=0
    )
    model.learn(40)
    assert model._n_updates > 0


@pytest.mark.parametrize(
    "space", [spaces.Discrete(5), spaces.MultiDiscrete([3, 4]), spaces.MultiBinary(6)], ids=lambda s: type(s).__name__
)
@pytest.mark.parametrize("cls", [PERReplayBuffer, PERDPPReplayBuffer], ids=lambda c: c.__name__)
def test_the_observation_spaces_sb3s_buffer_stores_are_taken(space: spaces.Space, cls: type) -> None:
    buf = cls(16, space, ACT, seed=0)
    buf.set_td_fn(lambda s: np.ones(len(s.indices)))
    space.seed(0)
    for _ in range(10):
        buf.add(np.array([space.sample()]), np.array([space.sample()]), np.array([[1]]), np.ones(1), np.zeros(1), [{}])
    s = buf.sample(4)
    assert s.observations.shape[0] == 4 and torch.isfinite(s.weights).all()


def test_a_dict_observation_space_is_one_line_naming_the_valid_ones() -> None:
    d = spaces.Dict({"a": OBS})
    with pytest.raises(ValueError, match="Box, Discrete, MultiDiscrete, MultiBinary\\), not Dict"):
        PERReplayBuffer(8, d, ACT)


def test_a_continuous_action_env_id_is_the_readmes_value_error_and_sb3s_assertion_error() -> None:
    from stable_baselines3 import DQN

    with pytest.raises(ValueError, match="PERDQN needs a Discrete action space"):
        PERDQN("MlpPolicy", "Pendulum-v1")
    with pytest.raises(AssertionError):  # what SB3's own DQN raises, so code written for it catches ours
        DQN("MlpPolicy", "Pendulum-v1")
    with pytest.raises(AssertionError, match="PERDQN needs a Discrete action space"):
        PERDQN("MlpPolicy", "Pendulum-v1")


def test_the_buffers_are_sb3s_n_step_buffers_with_the_models_n_and_gamma() -> None:
    from stable_baselines3.common.buffers import NStepReplayBuffer

    one = PERDQN("MlpPolicy", "CartPole-v1", seed=0)
    assert isinstance(one.replay_buffer, NStepReplayBuffer) and one.replay_buffer.n_steps == 1
    model = PERDQN("MlpPolicy", "CartPole-v1", n_steps=3, gamma=0.989, seed=0)
    assert isinstance(model.replay_buffer, NStepReplayBuffer)
    assert (model.replay_buffer.n_steps, model.replay_buffer.gamma) == (3, 0.989)


def test_loading_a_plain_sb3_buffer_is_refused_and_the_model_keeps_its_own(tmp_path) -> None:  # noqa: ANN001
    from stable_baselines3 import DQN

    plain = DQN("MlpPolicy", "CartPole-v1", learning_starts=10, seed=0)
    plain.learn(30)
    plain.save_replay_buffer(tmp_path / "plain.pkl")
    model = PERDQN("MlpPolicy", "CartPole-v1", learning_starts=10, seed=0)
    mine = model.replay_buffer
    with pytest.raises(ValueError, match="holds a ReplayBuffer, not one of PERReplayBuffer"):
        model.load_replay_buffer(tmp_path / "plain.pkl")
    assert model.replay_buffer is mine
    model.learn(30)  # trains on as before
