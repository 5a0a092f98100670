"""MinAtar through its Gymnasium ids: registered on demand, boolean image observations, no time limit."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from perdpp.agents.config import build
from perdpp.agents.loop import train_group
from perdpp.envs import gym_spec
from perdpp.envs.gym_spec import UNLIMITED_EVAL_STEPS, load_gym_task

#: CartPole-v1's digest before observation shapes were part of a task: a 1-D float task's digest stays.
CARTPOLE_DIGEST = "971ec75bae4dde75d45f62773979cd1e314ee4a939dfc2cd5079f1405c2e0de3"


def test_a_one_dimensional_float_task_keeps_its_digest() -> None:
    task = load_gym_task("CartPole-v1")
    assert task.obs_shape == (4,) and not task.obs_bool and task.eval_step_limit == 500
    assert task.digest() == CARTPOLE_DIGEST


def test_a_missing_minatar_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "minatar.gym", None)  # import fails as if it were not installed
    monkeypatch.setattr(gym_spec.gym, "registry", {})
    with pytest.raises(ValueError, match=r"needs the minatar package \(GPL-3.0.*perdpp-bench\[minatar\]") as exc:
        gym_spec.register_namespace("MinAtar/Breakout-v0")
    assert "\n" not in str(exc.value)


minatar = pytest.importorskip("minatar", reason="the optional minatar extra is not installed")


@pytest.mark.parametrize(
    "env_id,shape,actions", [("MinAtar/Breakout-v0", (10, 10, 4), 6), ("MinAtar/Freeway-v0", (10, 10, 7), 6)]
)
def test_minatar_ids_are_tasks(env_id: str, shape: tuple[int, ...], actions: int) -> None:
    task = load_gym_task(env_id)
    assert task.obs_shape == shape and task.obs_dim == int(np.prod(shape)) and task.obs_bool
    assert task.n_actions == actions and task.max_episode_steps is None
    assert task.eval_step_limit == UNLIMITED_EVAL_STEPS
    assert task.digest() != load_gym_task("MinAtar/Breakout-v1").digest()
    assert load_gym_task("MinAtar/Breakout-v1").n_actions == 3  # the minimal action set


def test_an_unlimited_id_outside_minatar_is_still_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    import gymnasium as gym

    gym.register(id="PerdppTestUnlimited-v0", entry_point="gymnasium.envs.classic_control:CartPoleEnv")
    try:
        with pytest.raises(ValueError, match="has no time limit"):
            load_gym_task("PerdppTestUnlimited-v0")
    finally:
        del gym.registry["PerdppTestUnlimited-v0"]


TINY = {
    "env.kind": "gym",
    "env.map": "MinAtar/Breakout-v0",
    "train.epochs": 2,
    "train.epoch_steps": 150,
    "agent.learning_starts": 40,
    "agent.batch_size": 16,
    "agent.hidden": "16",
    "sampler.capacity": 400,
    "agent.reward_scale": 1.0,
    "train.eval_episodes": 2,
}


@pytest.mark.parametrize("sampler", ["uniform", "per", "per_laber", "per_dpp"])
def test_dqn_trains_on_minatar_and_a_seed_is_itself_in_a_group(sampler: str) -> None:
    cfg = build("dqn", sampler, TINY)
    (alone,) = train_group(cfg, [1]).results
    group = train_group(cfg, [0, 1]).results
    assert alone.obs_dim == 400 and alone.n_actions == 6 and alone.max_episode_steps is None
    assert alone.episodes > 0 and alone.eval_episodes == 2
    assert _timeless(group[1].curve) == _timeless(alone.curve) and group[1].eval_return == alone.eval_return


def _timeless(curve: list[dict]) -> list[dict]:
    return [{k: v for k, v in e.items() if k not in ("wall_s", "clustering_s")} for e in curve]


def test_minatar_observations_are_stored_as_booleans() -> None:
    from perdpp.agents.gym_task import GymTaskEnv
    from perdpp.agents.loop import make_buffer
    from perdpp.bench.limits import group_bytes

    cfg = build("dqn", "uniform", TINY)
    task = GymTaskEnv(cfg, 1)
    assert task.obs_dtype == np.bool_
    buf = make_buffer(cfg, [0], task.obs_dim, task.n_actions, task.obs_dtype)
    assert buf.obs_dtype == np.bool_
    big = build("dqn", "uniform", {**TINY, "sampler.capacity": 100_000})
    replay, _ = group_bytes(big, 10)
    assert replay < 1.0e9  # float32 storage of 10 seeds x 100k Breakout transitions would take 3.3 GB
