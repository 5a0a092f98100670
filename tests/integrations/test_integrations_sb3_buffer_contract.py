"""Every prioritized SB3 buffer holds and returns transitions as SB3's own ``ReplayBuffer`` does: the same data
into both, the same slots out, field by field (dtypes, wrap-around, several envs, timeouts handled or not,
``VecNormalize``), and a saved buffer loads back into training."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3.common.buffers import ReplayBuffer  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

from perdpp.integrations.sb3 import (  # noqa: E402
    PERDQN,
    LaBERReplayBuffer,
    PERDPPReplayBuffer,
    PERLaBERReplayBuffer,
    PERRankReplayBuffer,
    PERReplayBuffer,
)

ALL = [PERReplayBuffer, PERRankReplayBuffer, PERDPPReplayBuffer, LaBERReplayBuffer, PERLaBERReplayBuffer]
FIELDS = ("observations", "actions", "next_observations", "dones", "rewards")


def _spaces(kind: str) -> tuple[spaces.Space, spaces.Space]:
    if kind == "image":
        return spaces.Box(0, 255, shape=(4, 5, 3), dtype=np.uint8), spaces.Discrete(3)
    return spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32), spaces.Discrete(3)


def _fill(bufs: list, obs_space: spaces.Space, steps: int, n_envs: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    obs_space.seed(seed)
    for _ in range(steps):
        obs = np.stack([obs_space.sample() for _ in range(n_envs)])
        nobs = np.stack([obs_space.sample() for _ in range(n_envs)])
        act = rng.integers(0, 3, size=(n_envs, 1))
        rew = rng.normal(size=n_envs).astype(np.float32)
        done = rng.random(n_envs) < 0.2
        infos = [{"TimeLimit.truncated": bool(d and rng.random() < 0.5)} for d in done]
        for b in bufs:
            b.add(obs, nobs, act, rew, done, infos)


def _compare(ours, sb3, env=None) -> None:  # noqa: ANN001
    """Every stored (position, env) of ``sb3`` against the same slot of ``ours``."""
    upper = sb3.buffer_size if sb3.full else sb3.pos
    pos = np.repeat(np.arange(upper), sb3.n_envs)
    envs = np.tile(np.arange(sb3.n_envs), upper)
    theirs = sb3._get_samples(pos, env=env) if sb3.n_envs == 1 else None
    if theirs is None:  # SB3 draws the env of each row from numpy's global generator: give it ours
        state = np.random.get_state()
        np.random.randint = _fixed(envs, np.random.randint)
        try:
            theirs = sb3._get_samples(pos, env=env)
        finally:
            np.random.randint = np.random.randint.original
            np.random.set_state(state)
    mine = ours.gather(pos * ours.n_envs + envs, np.ones(pos.size, np.float32), env)
    for f in FIELDS:
        a, b = getattr(mine, f), getattr(theirs, f)
        assert a.dtype == b.dtype, f
        np.testing.assert_array_equal(a.numpy(), b.numpy(), err_msg=f)


def _fixed(values: np.ndarray, original):  # noqa: ANN001, ANN202
    def randint(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        return values.copy()

    randint.original = original
    return randint


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
@pytest.mark.parametrize("kind", ["vector", "image"])
@pytest.mark.parametrize("n_envs", [1, 3])
@pytest.mark.parametrize("steps", [5, 23], ids=["part-full", "wrapped"])
@pytest.mark.parametrize("timeouts", [True, False], ids=["timeouts-handled", "timeouts-as-dones"])
def test_transitions_come_back_as_sb3s_buffer_gives_them(
    cls: type, kind: str, n_envs: int, steps: int, timeouts: bool
) -> None:
    obs_space, act_space = _spaces(kind)
    kw = {"n_envs": n_envs, "handle_timeout_termination": timeouts}
    ours = cls(24, obs_space, act_space, seed=0, **kw)
    sb3 = ReplayBuffer(24, obs_space, act_space, **kw)
    _fill([ours, sb3], obs_space, steps, n_envs)
    assert (ours.pos, ours.full) == (sb3.pos, sb3.full)
    _compare(ours, sb3)
    if kind == "image":
        assert ours.observations.dtype == np.uint8  # stored in the space's own dtype, as SB3 stores it


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_vecnormalize_normalises_samples_as_sb3s_buffer_does(cls: type) -> None:
    venv = VecNormalize(make_vec_env("CartPole-v1", n_envs=2, seed=0), norm_obs=True, norm_reward=True)
    venv.reset()
    for _ in range(30):  # running statistics to normalise with
        venv.step(np.array([venv.action_space.sample() for _ in range(2)]))
    obs_space, act_space = venv.observation_space, venv.action_space
    ours = cls(16, obs_space, act_space, n_envs=2, seed=0)
    sb3 = ReplayBuffer(16, obs_space, act_space, n_envs=2)
    _fill([ours, sb3], obs_space, 10, 2)
    _compare(ours, sb3, env=venv)


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_a_saved_buffer_loads_into_a_new_model_that_trains_on(cls: type, tmp_path) -> None:  # noqa: ANN001
    env = make_vec_env("CartPole-v1", n_envs=2, seed=0)
    model = PERDQN("MlpPolicy", env, replay_buffer_class=cls, learning_starts=20, batch_size=8, seed=0)
    model.learn(80)
    model.save_replay_buffer(tmp_path / "buf.pkl")
    other = PERDQN("MlpPolicy", env, replay_buffer_class=cls, learning_starts=20, batch_size=8, seed=1)
    other.load_replay_buffer(tmp_path / "buf.pkl")
    buf = other.replay_buffer
    assert isinstance(buf, cls) and buf.pos == model.replay_buffer.pos and buf.n_envs == 2
    np.testing.assert_array_equal(buf.observations, model.replay_buffer.observations)
    updates = other._n_updates
    other.learn(40, reset_num_timesteps=False)
    assert other._n_updates > updates


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
@pytest.mark.parametrize(
    "act_space",
    [spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32), spaces.MultiDiscrete([3, 2]), spaces.MultiBinary(3)],
    ids=lambda s: type(s).__name__,
)
def test_the_action_spaces_sb3s_buffer_stores_are_taken(cls: type, act_space: spaces.Space) -> None:
    obs_space = spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32)
    ours = cls(16, obs_space, act_space, seed=0)
    sb3 = ReplayBuffer(16, obs_space, act_space)
    ours.set_td_fn(lambda s: np.abs(s.rewards.numpy().reshape(-1)) + 0.1)
    act_space.seed(0)
    rng = np.random.default_rng(0)
    for _ in range(10):
        o, n = rng.normal(size=(1, 3)).astype(np.float32), rng.normal(size=(1, 3)).astype(np.float32)
        a, r = np.array([act_space.sample()]), rng.normal(size=1).astype(np.float32)
        for b in (ours, sb3):
            b.add(o, n, a, r, np.zeros(1), [{}])
    _compare(ours, sb3)
    s = ours.sample(4)  # PER-DPP's features take the action's own numbers where there is no one-hot
    assert s.actions.shape == (4, *sb3.actions.shape[2:]) and torch.isfinite(s.weights).all()


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_slots_written_past_add_join_the_sampler(cls: type) -> None:
    obs_space, act_space = _spaces("vector")
    buf = cls(8, obs_space, act_space, seed=0)
    buf.set_td_fn(lambda s: np.abs(s.rewards.numpy().reshape(-1)) + 0.1)
    buf.observations[:] = np.arange(8, dtype=np.float32)[:, None, None]  # arrays filled by hand, as SB3's tests do
    buf.full = True
    s = buf.sample(6)
    assert set(s.indices.tolist()) <= set(range(8)) and torch.isfinite(s.weights).all()
    np.testing.assert_array_equal(s.observations[:, 0].numpy(), s.indices.astype(np.float32))
