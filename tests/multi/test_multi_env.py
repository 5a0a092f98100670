"""MultiMazeEnv as a PettingZoo ParallelEnv: official checkers, spaces, seeding, rendering, single-agent parity."""

from __future__ import annotations

import warnings

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test
from pettingzoo.utils import parallel_to_aec

import perdpp.envs.multi  # noqa: F401  (binds envs.multi)
from perdpp import envs
from perdpp.envs.multi import MultiMazeEnv, load_multi_map, obs_size

IDS = sorted(i for i in pettingzoo.parallel_registry if i.startswith("perdpp/"))


def test_registry_holds_every_id() -> None:
    assert set(IDS) == set(envs.multi.env_ids())
    assert "perdpp/MultiMaze-v0" in IDS
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # pettingzoo warns when an id is overridden
        envs.multi.register_envs()
    with pytest.raises(ValueError, match="unknown multi-agent env id 'nope'.*perdpp/MultiMaze-v0"):
        envs.multi.make("nope")


@pytest.mark.parametrize("env_id", IDS)
def test_parallel_api_test(env_id: str) -> None:
    parallel_api_test(pettingzoo.make("parallel", env_id), num_cycles=200)


@pytest.mark.parametrize("env_id", IDS)
def test_parallel_seed_test(env_id: str) -> None:
    parallel_seed_test(lambda: pettingzoo.make("parallel", env_id), num_cycles=100)


@pytest.mark.parametrize("env_id", IDS)
def test_aec_api_test_through_the_conversion(env_id: str) -> None:
    api_test(parallel_to_aec(pettingzoo.make("parallel", env_id)), num_cycles=100)


@pytest.mark.parametrize("env_id", IDS)
def test_render_test(env_id: str) -> None:
    def env_fn(render_mode: str | None = None) -> object:
        return parallel_to_aec(pettingzoo.make("parallel", env_id, render_mode=render_mode))

    render_test(env_fn)


def test_spaces_are_the_same_objects_and_documented_size() -> None:
    env = MultiMazeEnv("multi_cross")
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
        assert env.observation_space(a).shape == (obs_size(3),) == (21,)
        assert env.action_space(a).n == 8
    with pytest.raises(ValueError, match="unknown agent 'agent_9'"):
        env.observation_space("agent_9")


def test_reset_observation_layout() -> None:
    env = MultiMazeEnv("multi_pair")
    obs, infos = env.reset(seed=0)
    # A at (2,0), goal (2,5) on a 6x6 grid: dx = 5/5, dy = 0; left, left-front, left-back are off the grid.
    o = obs["agent_0"]
    assert o.dtype == np.float32 and o.shape == (20,)
    assert o[0] == 1.0 and o[1] == 0.0
    np.testing.assert_array_equal(o[2:10], [0, 0, 1, 0, 1, 1, 0, 0])
    np.testing.assert_array_equal(o[10:18], 0)
    np.testing.assert_array_equal(o[18:], [1, 0])
    np.testing.assert_array_equal(obs["agent_1"][18:], [0, 1])
    assert infos["agent_0"]["position"].tolist() == [2, 0]
    assert all(env.observation_space(a).contains(obs[a]) for a in env.agents)


def test_neighbouring_agent_is_blocked_and_flagged() -> None:
    env = MultiMazeEnv(envs.multi.parse_multi_map("....\n.Ab.\n.Ba.\n....\n"))
    obs, _ = env.reset()
    # B sits right below A (action 1 "back"); A sits right above B (action 0 "front").
    a, b = obs["agent_0"], obs["agent_1"]
    assert a[2 + 1] == 1.0 and a[10 + 1] == 1.0 and a[10:18].sum() == 1
    assert b[2 + 0] == 1.0 and b[10 + 0] == 1.0 and b[10:18].sum() == 1


def test_same_seed_same_episode_and_random_placement() -> None:
    def run(seed: int) -> list:
        env = MultiMazeEnv("map2", k=4, placement_seed=None)
        env.reset(seed=seed)
        out = [env.maze.starts.tolist(), env.maze.goals.tolist()]
        rng = np.random.default_rng(1)
        while env.agents:
            o, r, *_ = env.step({a: int(rng.integers(8)) for a in env.agents})
            out.append(sorted(r.items()))
        return out

    assert run(3) == run(3)
    assert run(3)[:2] != run(4)[:2]


def test_fixed_placement_is_the_same_task_every_reset() -> None:
    env = MultiMazeEnv("map1", k=3, placement_seed=5)
    env.reset(seed=0)
    first = env.maze.to_text()
    env.reset(seed=1)
    assert env.maze.to_text() == first
    assert env.maze.name == "map1+k3@5"
    assert MultiMazeEnv("map1", k=3, placement_seed=6).maze.to_text() != first


@pytest.mark.parametrize("map_name", ["map1", "map3"])
def test_one_agent_is_the_single_agent_env(map_name: str) -> None:
    """k = 1 on a map: same transitions, rewards and the first 10 observation values as MazeEnv."""
    maze = envs.load_map(map_name)
    multi = MultiMazeEnv(
        envs.multi.MultiMap(maze.name, maze.grid, [maze.start], [maze.goal], ("A",)), max_episode_steps=30
    )
    single = envs.MazeEnv(maze, max_episode_steps=30)
    rng = np.random.default_rng(0)
    for _ in range(30):
        o1, _ = single.reset()
        o2, _ = multi.reset()
        np.testing.assert_array_equal(o1, o2["agent_0"][:10])
        done = False
        while not done:
            a = int(rng.integers(8))
            o1, r1, te1, tr1, i1 = single.step(a)
            o2, r2, te2, tr2, i2 = multi.step({"agent_0": a})
            np.testing.assert_array_equal(o1, o2["agent_0"][:10])
            assert (r1, te1, tr1) == (r2["agent_0"], te2["agent_0"], tr2["agent_0"])
            assert i1["success"] == i2["agent_0"]["success"] and i1["collision"] == i2["agent_0"]["collision"]
            assert i1["position"].tolist() == i2["agent_0"]["position"].tolist()
            done = te1 or tr1
        assert multi.agents == []


def test_truncation_ends_every_agent() -> None:
    env = MultiMazeEnv("multi_pair", max_episode_steps=3)
    env.reset()
    for _ in range(3):
        _, r, te, tr, _ = env.step({a: 0 for a in env.agents})  # up: A goes up, B stays at the top edge
    assert tr == {"agent_0": True, "agent_1": True} and env.agents == []


def test_bad_actions() -> None:
    env = MultiMazeEnv("multi_pair")
    env.reset()
    with pytest.raises(ValueError, match="missing \\['agent_1'\\]"):
        env.step({"agent_0": 0})
    with pytest.raises(ValueError, match="must be an int in 0..7"):
        env.step({"agent_0": 8, "agent_1": 0})


def test_render_frames() -> None:
    env = MultiMazeEnv("multi_pair", render_mode="ansi")
    env.reset()
    assert env.render() == "..B...\n......\nA....a\n......\n..b...\n......\n"
    rgb = MultiMazeEnv("multi_cross", render_mode="rgb_array")
    rgb.reset()
    frame = rgb.render()
    assert frame.shape == (9 * 16, 9 * 16, 3) and frame.dtype == np.uint8
    centres = [tuple(frame[r * 16 + 8, c * 16 + 8]) for r, c in rgb.maze.starts]
    assert len(set(centres)) == 3 and (255, 255, 255) not in centres and (0, 0, 0) not in centres


def test_done_agents_leave_the_frame() -> None:
    env = MultiMazeEnv(envs.multi.parse_multi_map("Aa..\n....\n..B.\n...b\n"), render_mode="ansi")
    env.reset()
    _, r, te, _, _ = env.step({"agent_0": 3, "agent_1": 0})
    assert r["agent_0"] == 500.0 and te["agent_0"] and env.agents == ["agent_1"]
    assert env.render() == "....\n..B.\n....\n...b\n"


def test_loads_letters_file_and_single_file(tmp_path) -> None:
    letters = tmp_path / "two.txt"
    letters.write_text("; two\nA..b\n....\n....\nB..a\n")
    assert MultiMazeEnv(str(letters)).maze.labels == ("A", "B")
    single = tmp_path / "one.txt"
    single.write_text("S...\n....\n....\n...G\n")
    m = load_multi_map(str(single), k=2, placement_seed=1)
    assert m.num_agents == 2 and m.name == "one+k2@1"


def test_import_envs_registers_the_multi_agent_ids_without_torch() -> None:
    import subprocess
    import sys

    code = (
        "import sys, envs, pettingzoo; pettingzoo.make('parallel', 'perdpp/MultiMaze-Pair-v0'); "
        "assert 'torch' not in sys.modules and 'agents' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
