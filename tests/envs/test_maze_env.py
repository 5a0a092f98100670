"""MazeEnv as a Gymnasium env: registry, checker, seeding, rendering."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from perdpp import envs
from perdpp.envs import MazeEnv, MazeVectorEnv

PERDPP_IDS = sorted(i for i in gym.registry if i.startswith("perdpp/Maze"))


def test_registry_holds_every_id() -> None:
    assert set(PERDPP_IDS) == set(envs.env_ids())
    for i in (
        "perdpp/Maze-Map1-v0",
        "perdpp/Maze-Map2-v0",
        "perdpp/Maze-Map3-v0",
        "perdpp/Maze-v0",
        "perdpp/Maze-Map1-v1",
        "perdpp/Maze-Map2-v1",
        "perdpp/Maze-Map3-v1",
    ):
        assert i in PERDPP_IDS


def test_paper_map_ids_are_versions_of_the_maps() -> None:
    for n in (1, 2, 3):
        v0 = gym.make(f"perdpp/Maze-Map{n}-v0").unwrapped.maze
        v1 = gym.make(f"perdpp/Maze-Map{n}-v1").unwrapped.maze
        assert v0.digest() == envs.load_map(f"map{n}-v0").digest()
        assert v1.digest() == envs.load_map(f"map{n}").digest() != v0.digest()
    for fam in envs.FAMILIES.values():
        assert fam.env_id in PERDPP_IDS


def test_registration_is_idempotent() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium warns on overriding an id
        envs.register_envs()
        envs.register_envs()


@pytest.mark.parametrize("env_id", PERDPP_IDS)
def test_check_env_over_registry(env_id: str) -> None:
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=False)
    assert isinstance(env.unwrapped, MazeEnv)
    env.close()


@pytest.mark.parametrize("env_id", PERDPP_IDS)
def test_make_vec_returns_native_vector_env(env_id: str) -> None:
    venv = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(venv, MazeVectorEnv)
    single = gym.make(env_id).unwrapped
    assert venv.maze == single.maze
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (3, 10) and obs.dtype == np.float32
    venv.close()


def test_generic_id_and_family_member_kwargs(tmp_path) -> None:
    assert gym.make("perdpp/Maze-v0", map="map3").unwrapped.maze.name == "map3"
    path = tmp_path / "tiny.txt"
    path.write_text("S...\n....\n....\n...G\n")
    assert gym.make("perdpp/Maze-v0", map=str(path)).unwrapped.maze.name == "tiny"
    fam = envs.FAMILIES["sparse16"]
    default = gym.make(fam.env_id).unwrapped.maze
    assert default.name == f"sparse16@{fam.eval_seeds[0]}"
    assert gym.make(fam.env_id, maze_seed=7).unwrapped.maze == fam.member(7)
    venv = gym.make_vec(fam.env_id, num_envs=2, vectorization_mode="vector_entry_point", maze_seed=7)
    assert venv.maze == fam.member(7)


def test_make_from_plain_interpreter() -> None:
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('perdpp.envs:perdpp/Maze-Map1-v0')\n"
        "obs, info = env.reset(seed=0)\n"
        "print(obs.shape, info['position'].tolist())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "(10,) [1, 1]"


def _rollout(env: gym.Env, seed: int, steps: int = 300) -> list:
    rng = np.random.default_rng(123)
    obs, info = env.reset(seed=seed)
    trace = [(obs.tolist(), info["position"].tolist())]
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(int(rng.integers(8)))
        trace.append((obs.tolist(), reward, term, trunc, info["position"].tolist()))
        if term or trunc:
            obs, info = env.reset()
            trace.append((obs.tolist(), info["position"].tolist()))
    return trace


@pytest.mark.parametrize("random_start", [False, True])
def test_seeded_determinism(random_start: bool) -> None:
    a = _rollout(MazeEnv("map2", random_start=random_start), seed=5)
    b = _rollout(MazeEnv("map2", random_start=random_start), seed=5)
    assert a == b
    if random_start:
        c = _rollout(MazeEnv("map2", random_start=True), seed=6)
        assert a != c


def test_random_start_covers_valid_cells_only() -> None:
    env = MazeEnv("map3", random_start=True)
    env.reset(seed=0)
    valid = {tuple(c) for c in envs.valid_starts(env.maze).tolist()}
    seen = set()
    for _ in range(2000):
        _, info = env.reset()
        cell = tuple(info["position"].tolist())
        assert cell in valid
        seen.add(cell)
    assert len(seen) > 0.9 * len(valid)
    assert env.maze.goal not in valid


def test_render_modes() -> None:
    env = MazeEnv("map1-v0", render_mode="ansi")
    env.reset(seed=0)
    text = env.render()
    assert isinstance(text, str)
    lines = text.splitlines()
    assert len(lines) == 16 and lines[1][1] == "A"
    env = MazeEnv("map1-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (256, 256, 3)
    assert frame[16 + 8, 16 + 8].tolist() == [220, 30, 30]  # the agent's cell, red
    assert frame[8, 4 * 16 + 8].tolist() == [0, 0, 0]  # (0, 4) is an obstacle on map1-v0
    with pytest.warns(UserWarning, match="render mode"):
        assert MazeEnv("map1").render() is None


def test_envs_does_not_import_heavy_or_sibling_packages() -> None:
    code = (
        "import sys, envs\n"
        "bad = [m for m in ('torch', 'samplers', 'agents', 'bench', 'matplotlib') if m in sys.modules]\n"
        "print(bad)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]"


def test_pickle_roundtrip_steps_alike() -> None:
    import pickle

    env = MazeEnv("map2", random_start=True)
    env.reset(seed=3)
    clone = pickle.loads(pickle.dumps(env))
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = int(rng.integers(8))
        x, y = env.step(a), clone.step(a)
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:4] == y[1:4]
        if x[2] or x[3]:
            np.testing.assert_array_equal(env.reset()[0], clone.reset()[0])


def test_draw_png_several_paths(tmp_path) -> None:
    import io

    maze = envs.load_map("map1")
    sol = envs.solve(maze)
    buf = io.BytesIO()
    envs.render.draw_png(maze, buf, paths={"oracle": sol.path, "other": sol.path[:5]}, title="two paths")
    assert buf.getvalue()[:4] == b"\x89PNG"
    envs.render.draw_png(maze, tmp_path / "plain.png")
    assert (tmp_path / "plain.png").stat().st_size > 1000
    text = envs.render.render_text(maze, position=(1, 1), path=sol.path)
    assert text.count("*") == sol.length - 1 and "A" in text and "G" in text


@pytest.mark.parametrize("render_mode", ["ansi", "rgb_array"])
def test_check_env_with_render_modes(render_mode: str) -> None:
    env = gym.make("perdpp/Maze-Map1-v0", render_mode=render_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=False)
