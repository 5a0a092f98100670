"""The episode limit comes from the registered spec (Gymnasium's TimeLimit), not from the env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from perdpp import envs
from perdpp.envs import MazeEnv, MazeVectorEnv, parse_map
from perdpp.envs.maze_env import MAX_EPISODE_STEPS

# The start sits on the top edge: "up" (action 0) leaves the agent in place forever.
EDGE = parse_map("S...\n....\n....\n...G\n", name="edge")
UP = 0


def _steps_until_truncated(env: gym.Env, limit: int) -> int:
    env.reset(seed=0)
    for t in range(1, limit + 2):
        _, _, terminated, truncated, _ = env.step(UP)
        assert not terminated
        if truncated:
            return t
    raise AssertionError("never truncated")


@pytest.mark.parametrize("env_id", envs.env_ids())
def test_every_spec_carries_the_limit(env_id: str) -> None:
    assert gym.spec(env_id).max_episode_steps == MAX_EPISODE_STEPS == 100


def test_make_applies_and_overrides_the_limit() -> None:
    env = gym.make("perdpp/Maze-v0", map=EDGE)
    assert isinstance(env, gym.wrappers.TimeLimit) or any(isinstance(w, gym.wrappers.TimeLimit) for w in _wrappers(env))
    assert env.unwrapped.max_episode_steps is None
    assert _steps_until_truncated(env, 100) == 100
    assert _steps_until_truncated(gym.make("perdpp/Maze-v0", map=EDGE, max_episode_steps=200), 200) == 200
    assert _steps_until_truncated(gym.make("perdpp/Maze-v0", map=EDGE, max_episode_steps=7), 7) == 7


def _wrappers(env: gym.Env) -> list[gym.Env]:
    out = []
    while isinstance(env, gym.Wrapper):
        out.append(env)
        env = env.env
    return out


def test_make_vec_takes_the_limit_from_the_spec_or_the_keyword() -> None:
    vec = gym.make_vec("perdpp/Maze-v0", num_envs=2, vectorization_mode="vector_entry_point", map=EDGE)
    assert isinstance(vec, MazeVectorEnv) and vec.max_episode_steps == 100
    vec = gym.make_vec(
        "perdpp/Maze-v0", num_envs=2, vectorization_mode="vector_entry_point", map=EDGE, max_episode_steps=9
    )
    assert vec.max_episode_steps == 9
    vec.reset(seed=0)
    for t in range(1, 10):
        _, _, term, trunc, _ = vec.step(np.zeros(2, dtype=np.int64))
        assert not term.any()
        assert trunc.all() == (t == 9)


def test_direct_env_has_no_limit_unless_given() -> None:
    env = MazeEnv(EDGE)
    env.reset(seed=0)
    for _ in range(300):
        _, _, terminated, truncated, _ = env.step(UP)
        assert not terminated and not truncated
    assert _steps_until_truncated(MazeEnv(EDGE, max_episode_steps=5), 5) == 5


def test_time_limit_marks_a_terminating_last_step_truncated_too() -> None:
    # Gymnasium's rule (the in-env limit and the vector env say "not terminated").
    line = parse_map("S.G.\n....\n....\n....\n", name="line")
    env = gym.make("perdpp/Maze-v0", map=line, max_episode_steps=2)
    env.reset(seed=0)
    assert env.step(3)[2:4] == (False, False)
    _, reward, terminated, truncated, info = env.step(3)
    assert (terminated, truncated, info["success"], reward) == (True, True, True, 500.0)
    inner = MazeEnv(line, max_episode_steps=2)
    inner.reset(seed=0)
    inner.step(3)
    assert inner.step(3)[2:4] == (True, False)


@pytest.mark.parametrize("bad", [3.5, "3", True, np.float32(2), np.bool_(True), -1, 8, None, [1], np.array([1])])
def test_bad_actions_are_refused(bad: object) -> None:
    env = MazeEnv(EDGE)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an int in 0\.\.7"):
        env.step(bad)


@pytest.mark.parametrize("good", [3, np.int64(3), np.int8(3), np.array(3)])
def test_integer_actions_are_taken(good: object) -> None:
    env = MazeEnv(EDGE)
    env.reset(seed=0)
    assert env.step(good)[4]["position"].tolist() == [0, 1]


def test_stepping_a_finished_episode_raises() -> None:
    env = MazeEnv(EDGE, max_episode_steps=1)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(UP)
    env.reset(seed=0)
    assert env.step(UP)[3]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(UP)
    env.reset(seed=0)
    obstacle = MazeEnv(parse_map("S#..\n....\n....\n...G\n", name="o"))
    obstacle.reset(seed=0)
    assert obstacle.step(3)[2]
    with pytest.raises(RuntimeError, match="reset"):
        obstacle.step(1)


@pytest.mark.parametrize("start", [(1.5, 1), (1, 1.0), ("1", 1), (True, 1), (1,), (1, 2, 3), 5])
def test_bad_start_options_are_refused(start: object) -> None:
    env = MazeEnv(EDGE)
    with pytest.raises(ValueError, match="start must be a"):
        env.reset(seed=0, options={"start": start})
    assert env.reset(seed=0, options={"start": (np.int64(1), 1)})[1]["position"].tolist() == [1, 1]
