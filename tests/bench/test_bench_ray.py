"""The Ray executor on a local one-CPU Ray instance (skipped only without the ray extra)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from perdpp.bench.executors.experiment import run_experiment  # noqa: E402
from perdpp.bench.grid import GridSpec, expand, merge_flags  # noqa: E402
from perdpp.bench.store import Store  # noqa: E402

TINY_SET = [
    "train.epochs=2",
    "train.epoch_steps=100",
    "train.final_window=1",
    "agent.learning_starts=50",
    "env.max_episode_steps=50",
]


def test_ray_runs_a_tiny_grid_and_the_driver_writes(tmp_path: Path) -> None:
    store = tmp_path / "ray.db"
    spec = merge_flags(GridSpec(name="raytiny"), runs="dqn:uniform", maps="map1,map2", seeds="0-1", sets=TINY_SET)
    exp = expand(spec)
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        closed = run_experiment(exp, str(store), executor="ray", claim_until=time.time() - 1.0)
        assert not closed.failures and closed.committed == 0 and closed.done_after == 0  # the window had ended
        out = run_experiment(exp, str(store), executor="ray")
        assert out.ok and out.committed == 4
        again = run_experiment(exp, str(store), executor="ray")  # resume: nothing left
        assert again.committed == 0 and again.done_before == 4
    finally:
        ray.shutdown()
    with Store(store) as st:
        runs = st.runs("raytiny")
    assert sorted((r["map"], r["seed"]) for r in runs) == [("map1", 0), ("map1", 1), ("map2", 0), ("map2", 1)]
    # The machine and versions are the Ray worker's, reported back to the driver.
    assert all(r["machine"]["host"] and "ray" in r["packages"] for r in runs)
    assert all(r["result"]["curve"] and r["result"]["env_steps"] > 0 for r in runs)


def test_ship_wheel_builds_the_whole_suite_for_the_workers(tmp_path: Path) -> None:
    import zipfile

    from perdpp.bench.executors import ship

    wheel = ship.build_wheel(tmp_path)
    names = zipfile.ZipFile(wheel).namelist()
    assert "perdpp/envs/maze_env.py" in names and "perdpp/bench/executors/runner.py" in names
    env = ship.runtime_env(wheel)
    assert env == {"py_modules": [str(wheel.resolve())]}
    with pytest.raises(ValueError, match="not a wheel"):
        ship.runtime_env(tmp_path / "nope.zip")


@pytest.mark.slow
def test_ray_workers_run_from_the_shipped_wheel(tmp_path: Path) -> None:
    from perdpp.bench.executors import ship

    wheel = ship.build_wheel(tmp_path / "w")
    store = tmp_path / "ray.db"
    spec = merge_flags(GridSpec(name="rayship"), runs="dqn:uniform", maps="map1", seeds="0", sets=TINY_SET)
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, runtime_env=ship.runtime_env(wheel))
    try:
        out = run_experiment(expand(spec), str(store), executor="ray")
        assert out.ok and out.committed == 1
    finally:
        ray.shutdown()
