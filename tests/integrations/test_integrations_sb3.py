"""``perdpp.integrations.sb3`` against the real Stable-Baselines3: buffers, PERDQN, save/load, errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from scipy.stats import chisquare  # noqa: E402
from stable_baselines3 import DQN  # noqa: E402
from stable_baselines3.common.buffers import ReplayBuffer  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402

from perdpp.integrations.sb3 import PERDQN, PERDPPReplayBuffer, PERReplayBuffer  # noqa: E402

from maze_helpers import greedy_reaches_goal, small_maze_env  # noqa: E402

OBS = spaces.Box(-np.inf, np.inf, shape=(2, 3), dtype=np.float32)
ACT = spaces.Discrete(4)


def _fill(buf: ReplayBuffer, steps: int, n_envs: int, timeout_every: int = 0) -> None:
    """``steps`` adds; obs[pos-th add, env] = (add count, env, ...) so a sample names its own slot."""
    for t in range(steps):
        obs = np.zeros((n_envs, 2, 3), np.float32)
        obs[:, 0, 0] = t
        obs[:, 0, 1] = np.arange(n_envs)
        nobs = obs + 0.5
        done = np.full(n_envs, t % 7 == 6)
        infos = [{"TimeLimit.truncated": bool(timeout_every and t % timeout_every == 0)} for _ in range(n_envs)]
        buf.add(obs, nobs, np.full((n_envs, 1), t % 4), np.full(n_envs, float(t)), done, infos)


def _small_dqn(cls, buffer_cls, env, **kw):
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
    return cls("MlpPolicy", env, **args)


@pytest.mark.parametrize("n_envs", [1, 3])
def test_samples_are_sb3_samples_of_the_named_slots(n_envs: int) -> None:
    buf = PERReplayBuffer(40 * n_envs, OBS, ACT, device="cpu", n_envs=n_envs, seed=0)
    _fill(buf, 55, n_envs, timeout_every=5)  # wraps the ring (40 adds per env)
    s = buf.sample(64)
    assert s.observations.shape == (64, 2, 3) and s.next_observations.shape == (64, 2, 3)
    assert s.actions.shape == (64, 1) and s.rewards.shape == (64, 1) and s.dones.shape == (64, 1)
    assert s.weights.shape == (64, 1) and s.weights.dtype == torch.float32 and s.indices.shape == (64,)
    pos, env = np.divmod(s.indices, n_envs)
    np.testing.assert_array_equal(s.observations[:, 0, 1].numpy(), env)
    t = s.observations[:, 0, 0].numpy().astype(int)
    np.testing.assert_array_equal(t % 40, pos)  # the add count that wrote the slot
    assert t.min() >= 15  # the overwritten first 15 adds are gone
    np.testing.assert_array_equal(s.rewards[:, 0].numpy(), t)
    np.testing.assert_array_equal(s.actions[:, 0].numpy(), t % 4)
    np.testing.assert_allclose(s.next_observations.numpy(), s.observations.numpy() + 0.5)
    # SB3's rule: a timeout is not a termination.
    expect_done = (t % 7 == 6) & ~(t % 5 == 0)
    np.testing.assert_array_equal(s.dones[:, 0].numpy().astype(bool), expect_done)


@pytest.mark.filterwarnings("ignore:.*without update_priorities")
def test_alpha_zero_samples_uniformly() -> None:
    n_envs, per_env = 2, 50
    buf = PERReplayBuffer(per_env * n_envs, OBS, ACT, device="cpu", n_envs=n_envs, seed=1, alpha=0.0)
    _fill(buf, 70, n_envs)
    rng = np.random.default_rng(0)
    counts = np.zeros(per_env * n_envs)
    for _ in range(300):
        s = buf.sample(32)
        np.add.at(counts, s.indices, 1)
        buf.update_priorities(s.indices, rng.exponential(size=32))  # alpha = 0: priorities stay 1
        assert np.all(s.weights.numpy() == 1.0)
    assert chisquare(counts).pvalue > 1e-3
    # and with alpha > 0 the same updates make it non-uniform
    buf = PERReplayBuffer(per_env * n_envs, OBS, ACT, device="cpu", n_envs=n_envs, seed=1, alpha=1.0)
    _fill(buf, 70, n_envs)
    buf.update_priorities(np.arange(100), np.where(np.arange(100) < 10, 10.0, 0.1))
    counts = np.zeros(100)
    for _ in range(100):
        np.add.at(counts, buf.sample(32).indices, 1)
    assert chisquare(counts).pvalue < 1e-6


@pytest.mark.parametrize("buffer_cls", [PERReplayBuffer, PERDPPReplayBuffer])
def test_priorities_change_after_train(buffer_cls) -> None:
    model = _small_dqn(PERDQN, buffer_cls, "CartPole-v1")
    model.learn(200)
    buf = model.replay_buffer
    prio = buf.priorities(np.arange(buf.size()))
    assert model._n_updates > 0
    assert np.unique(prio).size > 50  # |TD|-based, not the initial max priority everywhere
    assert buf.index_sampler.samples == model._n_updates
    if buffer_cls is PERDPPReplayBuffer:
        assert buf.index_sampler.refreshed == model._n_updates * 4 * 16  # K = 4 B candidates each time


def test_weights_enter_the_loss() -> None:
    """The weighted Huber loss PERDQN logs equals mean(w * huber) recomputed from the same batch."""
    model = _small_dqn(PERDQN, PERReplayBuffer, "CartPole-v1", learning_starts=1000)
    model.learn(300)  # fills the buffer, no training yet
    buf = model.replay_buffer
    buf.update_priorities(np.arange(buf.size()), np.linspace(0.1, 5, buf.size()))
    state = buf.index_sampler.state_dict()
    data = buf.sample(16)
    assert data.weights.min() < 0.99  # non-trivial weights
    current, target = model._q_and_target(data)
    expect = (data.weights * torch.nn.functional.smooth_l1_loss(current, target, reduction="none")).mean().item()
    buf.index_sampler.load_state_dict(state)  # train() draws the same batch again
    model.train(gradient_steps=1, batch_size=16)
    assert model.logger.name_to_value["train/loss"] == pytest.approx(expect, rel=1e-6)


def test_save_and_load_keep_training(tmp_path) -> None:
    model = _small_dqn(PERDQN, PERDPPReplayBuffer, "CartPole-v1")
    model.learn(200)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    prio = model.replay_buffer.priorities(np.arange(200))
    samples = model.replay_buffer.index_sampler.samples

    loaded = PERDQN.load(tmp_path / "model", env=gym.make("CartPole-v1"), device="cpu")
    loaded.load_replay_buffer(tmp_path / "buffer")
    buf = loaded.replay_buffer
    assert isinstance(buf, PERDPPReplayBuffer)
    assert buf.td_fn is not None and buf.td_fn.__self__ is loaded  # re-attached to the loaded model
    np.testing.assert_array_equal(buf.priorities(np.arange(200)), prio)
    assert buf.index_sampler.samples == samples
    loaded.learn(100, reset_num_timesteps=False)
    assert buf.index_sampler.samples > samples
    assert loaded._n_updates > model._n_updates


def test_bad_use_is_a_clear_error() -> None:
    dict_obs = spaces.Dict({"a": OBS})
    with pytest.raises(ValueError, match="not Dict; flatten it first.*FlattenObservation"):
        PERReplayBuffer(10, dict_obs, ACT)
    with pytest.raises(ValueError, match="optimize_memory_usage=False"):
        PERReplayBuffer(10, OBS, ACT, optimize_memory_usage=True)
    with pytest.raises(ValueError, match="takes the action spaces SB3's ReplayBuffer stores"):
        PERDPPReplayBuffer(10, OBS, spaces.Tuple((spaces.Discrete(2), spaces.Discrete(3))))
    with pytest.raises(ValueError, match="unknown parameter.*'beta'.*valid: alpha, beta0"):
        PERReplayBuffer(10, OBS, ACT, beta=0.5)
    with pytest.raises(ValueError, match="PERDQN needs a Discrete action space"):
        PERDQN("MlpPolicy", gym.make("Pendulum-v1"))
    with pytest.raises(ValueError, match="replay_buffer_class=PERReplayBuffer"):
        PERDQN("MlpPolicy", "CartPole-v1", replay_buffer_class=ReplayBuffer)
    # PER-DPP's candidate refresh without a TD function: plain SB3 DQN does not attach one.
    model = _small_dqn(DQN, PERDPPReplayBuffer, "CartPole-v1", learning_starts=32)
    with pytest.raises(ValueError, match="needs a TD function.*PERDQN.*set_td_fn.*refresh='chosen'"):
        model.learn(100)


def test_plain_dqn_with_per_buffer_warns() -> None:
    model = _small_dqn(DQN, PERReplayBuffer, "CartPole-v1", learning_starts=32)
    with pytest.warns(UserWarning, match="without update_priorities.*PERDQN"):
        model.learn(200)


def _cartpole(buffer_cls, steps: int, seed: int = 0, **buffer_kwargs) -> tuple[PERDQN, Monitor]:
    """``steps`` of DQN on CartPole-v1 with ``buffer_cls(**buffer_kwargs)``; the model and its Monitor."""
    # rl-baselines3-zoo's CartPole-v1 DQN settings.
    env = Monitor(gym.make("CartPole-v1"))
    model = PERDQN(
        "MlpPolicy",
        env,
        replay_buffer_class=buffer_cls,
        replay_buffer_kwargs=buffer_kwargs,
        learning_rate=2.3e-3,
        batch_size=64,
        buffer_size=100_000,
        learning_starts=1000,
        gamma=0.99,
        target_update_interval=10,
        train_freq=256,
        gradient_steps=128,
        exploration_fraction=0.16,
        exploration_final_eps=0.04,
        policy_kwargs=dict(net_arch=[256, 256]),
        seed=seed,
        device="cpu",
    )
    model.learn(steps)
    return model, env


def _second_half_mean(env: Monitor, steps: int) -> float:
    """Mean return of the episodes that ended in the second half of ``steps`` training steps."""
    returns = np.asarray(env.get_episode_rewards())
    ends = np.cumsum(env.get_episode_lengths())
    return float(returns[ends > steps // 2].mean())


# The learning test's statistic: the mean, over seeds 0 and 1, of the mean return of the episodes
# that ended in steps 15,000-30,000 (epsilon 0.04 by then). One seed's last 20 episodes was too
# noisy: DQN on CartPole climbs and collapses, and across CPUs (torch's numbers differ) seed 0 of
# PER-DPP gave 119 on one machine. Measured on a 2-core x86 box (seeds 0-5, 30,000 steps), the
# per-seed values were PER 171 218 148 155 152 242, PER-DPP inclusion 144 182 228 177 251 221, PER-DPP
# paper 323 142 177 201 262 153: the lowest mean of any two seeds 148, of seeds 0 and 1 163. A random
# policy averages about 22; buffers broken so that nothing is learned (all IS weights 0, or the
# terminations dropped) gave 13 and 10. The bar, 100 (4.5 times random, the pole held 100 steps on
# average through the whole second half), leaves a CPU change room and a non-learner none.
_CARTPOLE_STEPS, _CARTPOLE_SEEDS, _CARTPOLE_BAR = 30_000, (0, 1), 100.0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("buffer_cls", "buffer_kwargs"),
    [
        (PERReplayBuffer, {}),
        (PERDPPReplayBuffer, dict(weights="inclusion")),
        (PERDPPReplayBuffer, dict(weights="paper")),
    ],
    ids=["per", "per_dpp-inclusion", "per_dpp-paper"],
)
def test_cartpole_learns(buffer_cls, buffer_kwargs) -> None:
    torch.set_num_threads(1)
    per_seed = []
    for seed in _CARTPOLE_SEEDS:
        model, env = _cartpole(buffer_cls, _CARTPOLE_STEPS, seed, **buffer_kwargs)
        for name, value in buffer_kwargs.items():  # replay_buffer_kwargs reached the buffer
            assert getattr(model.replay_buffer.params, name) == value
        per_seed.append(_second_half_mean(env, _CARTPOLE_STEPS))
    assert np.mean(per_seed) >= _CARTPOLE_BAR, f"second-half mean returns per seed {per_seed}"


@pytest.mark.parametrize("buffer_cls", [PERReplayBuffer, PERDPPReplayBuffer])
def test_cartpole_fast_path(buffer_cls) -> None:
    """CI's short run of the CartPole setup: three training rounds of 128 updates, priorities written."""
    torch.set_num_threads(1)
    model, env = _cartpole(buffer_cls, 1536)  # trains after steps 1024, 1280, 1536
    assert model._n_updates == 3 * 128 and len(env.get_episode_rewards()) > 10
    assert np.unique(model.replay_buffer.priorities(np.arange(1536))).size > 100


def _maze_model(buffer_cls):
    return PERDQN(
        "MlpPolicy",
        small_maze_env(),
        replay_buffer_class=buffer_cls,
        learning_rate=1e-3,
        learning_starts=200,
        batch_size=32,
        gamma=0.9,
        train_freq=1,
        target_update_interval=200,
        exploration_fraction=0.5,
        policy_kwargs=dict(net_arch=[64, 64]),
        seed=0,
        device="cpu",
    )


@pytest.mark.slow
@pytest.mark.parametrize("buffer_cls", [PERReplayBuffer, PERDPPReplayBuffer])
def test_maze_goal_reached(buffer_cls) -> None:
    # 6,000 steps: seeds 0, 1 and 2 all reach the goal with either buffer (4,000 was enough for 2 of 3).
    torch.set_num_threads(1)
    model = _maze_model(buffer_cls)
    model.learn(6000)
    assert greedy_reaches_goal(lambda o: int(model.predict(o, deterministic=True)[0]), small_maze_env())


def test_maze_fast_path() -> None:
    torch.set_num_threads(1)
    model = _maze_model(PERDPPReplayBuffer)
    model.learn(400)
    assert model.replay_buffer.index_sampler.refreshed > 0
