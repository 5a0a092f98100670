"""Env steps per second: single MazeEnv, native MazeVectorEnv(64), SyncVectorEnv(64).

pytest-benchmark measures; nothing here asserts a time. Run
``pytest tests/benchmarks/test_env_bench.py --benchmark-only``; the last line
of the session prints env steps/s for each and the native/Sync ratio (target
>= 50x). With ``--benchmark-disable`` each body runs once, as a smoke test.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import SyncVectorEnv

from perdpp import envs  # noqa: F401 - registers the ids

ENV_ID = "perdpp/Maze-Map1-v0"
NUM_ENVS = 64
SINGLE_STEPS = 2000
VECTOR_STEPS = 200
SYNC_STEPS = 20

_RESULTS: dict[str, float] = {}


@pytest.fixture(scope="module", autouse=True)
def _report(request):
    yield
    if not _RESULTS:
        return
    parts = [f"{k} {v:,.0f} env steps/s" for k, v in _RESULTS.items()]
    if "native_vector_64" in _RESULTS and "sync_vector_64" in _RESULTS:
        parts.append(f"native/sync = {_RESULTS['native_vector_64'] / _RESULTS['sync_vector_64']:.1f}x")
    plugins = request.config.pluginmanager
    reporter = plugins.getplugin("terminalreporter")
    capture = plugins.getplugin("capturemanager")
    if reporter is not None and capture is not None:
        with capture.global_and_fixture_disabled():  # show it without -s
            reporter.write_line("\nenv throughput: " + "; ".join(parts))


def _record(benchmark, key: str, env_steps_per_call: int) -> None:
    stats = getattr(benchmark, "stats", None)
    if stats is None:  # --benchmark-disable: nothing was timed
        return
    sps = env_steps_per_call / stats.stats.median
    benchmark.extra_info["env_steps_per_s"] = sps
    _RESULTS[key] = sps


def test_single_env_steps(benchmark) -> None:
    env = gym.make(ENV_ID).unwrapped  # the bare env: its own cost, no wrappers
    env.reset(seed=0)
    env.step(0)  # compile / load the numba kernel outside the timed region
    actions = np.random.default_rng(0).integers(0, 8, SINGLE_STEPS).tolist()

    def run() -> None:
        env.reset(seed=0)
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()

    benchmark(run)
    _record(benchmark, "single_env", SINGLE_STEPS)
    env.reset(seed=0)
    obs, reward, *_ = env.step(0)
    assert obs.shape == (10,) and reward in (-500.0, -200.0, -100.0, 100.0, 500.0)


def test_native_vector_env_steps(benchmark) -> None:
    venv = gym.make_vec(ENV_ID, num_envs=NUM_ENVS, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 8, (VECTOR_STEPS, NUM_ENVS))
    venv.step(actions[0])  # warm the kernel

    def run() -> None:
        for a in actions:
            venv.step(a)

    benchmark(run)
    _record(benchmark, "native_vector_64", VECTOR_STEPS * NUM_ENVS)
    obs, rew, term, trunc, _ = venv.step(actions[0])
    assert obs.shape == (NUM_ENVS, 10) and rew.shape == term.shape == trunc.shape == (NUM_ENVS,)


def test_sync_vector_env_steps(benchmark) -> None:
    # As a user builds it: gym.make with its default wrappers, in a SyncVectorEnv.
    venv = SyncVectorEnv([lambda: gym.make(ENV_ID) for _ in range(NUM_ENVS)])
    venv.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 8, (SYNC_STEPS, NUM_ENVS))
    venv.step(actions[0])

    def run() -> None:
        for a in actions:
            venv.step(a)

    benchmark(run)
    _record(benchmark, "sync_vector_64", SYNC_STEPS * NUM_ENVS)
    obs, rew, term, trunc, _ = venv.step(actions[0])
    assert obs.shape == (NUM_ENVS, 10) and rew.shape == term.shape == trunc.shape == (NUM_ENVS,)
