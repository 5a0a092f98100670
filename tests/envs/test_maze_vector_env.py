"""The native vector env equals N single envs under Gymnasium's SyncVectorEnv."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from perdpp.envs import MazeEnv, MazeVectorEnv

KEYS = ("success", "collision", "position", "steps")
N = 6


def _pair(mode: AutoresetMode, map_name: str, random_start: bool, max_steps: int):
    native = MazeVectorEnv(N, map=map_name, max_episode_steps=max_steps, random_start=random_start, autoreset_mode=mode)
    reference = SyncVectorEnv(
        [lambda: MazeEnv(map_name, max_episode_steps=max_steps, random_start=random_start) for _ in range(N)],
        autoreset_mode=mode,
    )
    return native, reference


def _same_info(a: dict, b: dict) -> None:
    for key in KEYS:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        np.testing.assert_array_equal(a[f"_{key}"], b[f"_{key}"], err_msg=f"_{key}")


@pytest.mark.parametrize("mode", list(AutoresetMode), ids=lambda m: m.value)
@pytest.mark.parametrize(("map_name", "random_start", "max_steps"), [("map1", True, 9), ("map3", False, 25)])
def test_vector_equals_single_envs(mode: AutoresetMode, map_name: str, random_start: bool, max_steps: int) -> None:
    native, reference = _pair(mode, map_name, random_start, max_steps)
    rng = np.random.default_rng(7)
    obs_a, info_a = native.reset(seed=11)
    obs_b, info_b = reference.reset(seed=11)
    np.testing.assert_array_equal(obs_a, obs_b)
    _same_info(info_a, info_b)
    ended = 0
    for t in range(400):
        if t == 200:  # a full manual reset mid-run, unseeded: generators carry on
            obs_a, info_a = native.reset()
            obs_b, info_b = reference.reset()
            np.testing.assert_array_equal(obs_a, obs_b)
        actions = rng.integers(0, 8, size=N)
        a = native.step(actions)
        b = reference.step(actions)
        for x, y, name in zip(a[:4], b[:4], ("obs", "reward", "terminated", "truncated")):
            np.testing.assert_array_equal(x, y, err_msg=f"{name} at step {t}")
        _same_info(a[4], b[4])
        done = a[2] | a[3]
        ended += int(done.sum())
        if mode == AutoresetMode.SAME_STEP and done.any():
            np.testing.assert_array_equal(a[4]["_final_obs"], b[4]["_final_obs"])
            for i in np.flatnonzero(done):
                np.testing.assert_array_equal(a[4]["final_obs"][i], b[4]["final_obs"][i])
            fa, fb = a[4]["final_info"], b[4]["final_info"]
            for key in KEYS:
                np.testing.assert_array_equal(fa[key][done], fb[key][done], err_msg=key)
        if mode == AutoresetMode.DISABLED and done.any():
            obs_a, _ = native.reset(options={"reset_mask": done})
            obs_b, _ = reference.reset(options={"reset_mask": done.copy()})
            np.testing.assert_array_equal(obs_a[done], obs_b[done])
    assert ended > 20  # the run exercised many autoresets


def test_spaces_and_dtypes() -> None:
    venv = MazeVectorEnv(4)
    assert venv.observation_space.shape == (4, 10)
    assert venv.action_space.nvec.tolist() == [8] * 4
    assert venv.single_action_space.n == 8
    obs, info = venv.reset(seed=0)
    obs2, reward, term, trunc, info = venv.step(venv.action_space.sample())
    assert obs2.dtype == np.float32 and reward.dtype == np.float64
    assert term.dtype == bool and trunc.dtype == bool
    assert info["success"].dtype == bool and info["position"].shape == (4, 2)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP


def test_returned_arrays_are_not_reused() -> None:
    venv = MazeVectorEnv(2, map="map2")
    obs0, _ = venv.reset(seed=0)
    kept = obs0.copy()
    venv.step(np.array([7, 7]))
    np.testing.assert_array_equal(obs0, kept)


def test_same_step_outcome_readable_without_python_loops() -> None:
    venv = MazeVectorEnv(3, map="map1", autoreset_mode="SameStep")
    venv.reset(seed=0)
    # From (1,1): 3 = right is the obstacle at (1,2); 0 = up is free.
    _, reward, term, _, info = venv.step(np.array([3, 0, 3]))
    assert term.tolist() == [True, False, True]
    assert info["final_info"]["collision"].tolist() == [True, False, True]
    assert info["_final_info"].tolist() == [True, False, True]
    assert info["collision"].tolist() == [False, False, False]  # top level: the reset info
    assert info["position"][0].tolist() == [1, 1]


def test_bad_arguments() -> None:
    venv = MazeVectorEnv(2)
    with pytest.raises(Exception, match="reset"):
        venv.step(np.array([0, 0]))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.array([0, 0, 0]))
    with pytest.raises(ValueError, match="0..7"):
        venv.step(np.array([0, 9]))
    with pytest.raises(ValueError, match="integers"):
        venv.step(np.array([0.5, 1.0]))
    with pytest.raises(ValueError, match="num_envs"):
        MazeVectorEnv(0)
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.array([1, 0])})


def test_render_one_frame_per_env() -> None:
    venv = MazeVectorEnv(2, map="map1", render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and frames[0].shape == (256, 256, 3)
