"""The paper's transition, reward and observation, case by case on hand-made maps."""

from __future__ import annotations

import numpy as np
import pytest

from perdpp import envs
from perdpp.envs import ACTIONS, MazeEnv, Rewards, parse_map

# 0 front/up, 1 back/down, 2 left, 3 right, 4 up-left, 5 down-left, 6 up-right, 7 down-right
UP, DOWN, LEFT, RIGHT, UP_LEFT, DOWN_LEFT, UP_RIGHT, DOWN_RIGHT = range(8)

SMALL = parse_map("S...\n.#..\n....\n...G\n", name="small")


def _env(maze=SMALL, **kw) -> MazeEnv:
    env = MazeEnv(map=maze, **kw)
    env.reset(seed=0)
    return env


def test_action_table_is_the_papers_order() -> None:
    expected = [[-1, 0], [1, 0], [0, -1], [0, 1], [-1, -1], [1, -1], [-1, 1], [1, 1]]
    assert ACTIONS.tolist() == expected
    assert ACTIONS.dtype == np.int64 and ACTIONS.shape == (8, 2)
    assert envs.ACTION_NAMES[4] == "left-front" and envs.ACTION_NAMES[7] == "right-back"


def test_off_grid_stays_with_stationary_penalty() -> None:
    env = _env()
    for action in (UP, LEFT, UP_LEFT, UP_RIGHT, DOWN_LEFT):
        obs, reward, terminated, truncated, info = env.step(action)
        assert reward == -200.0
        assert not terminated and not truncated
        assert info["position"].tolist() == [0, 0]
        assert not info["success"] and not info["collision"]


def test_obstacle_terminates_and_agent_stays() -> None:
    env = _env()
    obs, reward, terminated, truncated, info = env.step(DOWN_RIGHT)  # (1, 1) is '#'
    assert reward == -500.0
    assert terminated and not truncated
    assert info["collision"] and not info["success"]
    assert info["position"].tolist() == [0, 0]
    assert env.position == (0, 0)
    np.testing.assert_array_equal(obs, env.reset(options={"start": (0, 0)})[0])


def test_goal_terminates_with_success() -> None:
    env = _env()
    env.reset(options={"start": (2, 2)})
    obs, reward, terminated, truncated, info = env.step(DOWN_RIGHT)
    assert reward == 500.0
    assert terminated and not truncated
    assert info["success"] and not info["collision"]
    assert info["position"].tolist() == [3, 3]
    np.testing.assert_array_equal(obs[:2], [0.0, 0.0])


def test_closer_and_farther() -> None:
    env = _env()
    _, reward, terminated, _, info = env.step(DOWN)  # (0,0)->(1,0): d^2 18 -> 13
    assert reward == 100.0 and not terminated
    assert info["position"].tolist() == [1, 0]
    _, reward, terminated, _, _ = env.step(UP)  # back: 13 -> 18
    assert reward == -100.0 and not terminated


def test_equal_distance_counts_as_farther() -> None:
    maze = parse_map(".....\nS....\n..G..\n.....\n", name="ring")
    env = _env(maze)
    _, reward, terminated, _, info = env.step(UP_RIGHT)  # (1,0)->(0,1): d^2 5 -> 5
    assert info["position"].tolist() == [0, 1]
    assert reward == -100.0 and not terminated


def test_diagonal_checks_only_destination() -> None:
    maze = parse_map("S#..\n#...\n....\n...G\n", name="squeeze")
    env = _env(maze)
    _, reward, terminated, _, info = env.step(DOWN_RIGHT)
    assert info["position"].tolist() == [1, 1]
    assert reward == 100.0 and not terminated


def test_truncation_at_max_episode_steps() -> None:
    env = _env(max_episode_steps=3)
    for step in (1, 2):
        _, _, terminated, truncated, info = env.step(UP)
        assert not terminated and not truncated and info["steps"] == step
    _, _, terminated, truncated, info = env.step(UP)
    assert truncated and not terminated and info["steps"] == 3


def test_termination_wins_over_truncation() -> None:
    env = _env(max_episode_steps=1)
    _, _, terminated, truncated, _ = env.step(DOWN_RIGHT)
    assert terminated and not truncated


def test_reward_values_are_an_argument() -> None:
    rewards = Rewards(obstacle=-5.0, stationary=-2.0, farther=-1.0, closer=1.0, goal=5.0)
    env = _env(rewards=rewards)
    assert env.step(UP)[1] == -2.0
    assert env.step(DOWN)[1] == 1.0
    assert env.step(UP)[1] == -1.0
    env.reset(options={"start": (0, 0)})
    assert env.step(DOWN_RIGHT)[1] == -5.0
    env.reset(options={"start": (2, 2)})
    assert env.step(DOWN_RIGHT)[1] == 5.0
    assert Rewards() == Rewards(-500.0, -200.0, -100.0, 100.0, 500.0)


def _naive_obs(maze: envs.MazeMap, pos: tuple[int, int]) -> np.ndarray:
    r, c = pos
    gr, gc = maze.goal
    bits = []
    for dr, dc in ACTIONS.tolist():
        rr, cc = r + dr, c + dc
        outside = not (0 <= rr < maze.height and 0 <= cc < maze.width)
        bits.append(1.0 if outside or maze.grid[rr, cc] else 0.0)
    return np.array([(gc - c) / (maze.width - 1), (gr - r) / (maze.height - 1), *bits], dtype=np.float32)


def test_observation_at_corners_and_edges() -> None:
    open_map = parse_map("S....\n.....\n.....\n....G\n", name="open")  # 4 x 5, no obstacles
    env = MazeEnv(map=open_map)
    env.reset(seed=0)
    #            up down left right ul dl ur dr
    expected = {
        (0, 0): [1, 0, 1, 0, 1, 1, 1, 0],  # top-left corner
        (0, 4): [1, 0, 0, 1, 1, 0, 1, 1],  # top-right corner
        (3, 0): [0, 1, 1, 0, 1, 1, 0, 1],  # bottom-left corner
        (2, 4): [0, 0, 0, 1, 0, 0, 1, 1],  # right edge
        (0, 2): [1, 0, 0, 0, 1, 0, 1, 0],  # top edge
        (3, 2): [0, 1, 0, 0, 0, 1, 0, 1],  # bottom edge
        (1, 0): [0, 0, 1, 0, 1, 1, 0, 0],  # left edge
        (1, 2): [0, 0, 0, 0, 0, 0, 0, 0],  # interior
    }
    for cell, bits in expected.items():
        obs, _ = env.reset(options={"start": cell})
        assert obs.dtype == np.float32 and obs.shape == (10,)
        assert obs[2:].tolist() == bits, cell
        np.testing.assert_allclose(obs[:2], [(4 - cell[1]) / 4, (3 - cell[0]) / 3])


@pytest.mark.parametrize("name", ["map1", "map2", "map3", "small"])
def test_observation_matches_naive_reference_everywhere(name: str) -> None:
    maze = SMALL if name == "small" else envs.load_map(name)
    env = MazeEnv(map=maze)
    env.reset(seed=0)
    for r, c in envs.valid_starts(maze).tolist():
        obs, _ = env.reset(options={"start": (r, c)})
        np.testing.assert_array_equal(obs, _naive_obs(maze, (r, c)))


def test_step_matches_naive_rule_on_paper_maps() -> None:
    rng = np.random.default_rng(0)
    for name in envs.paper_maps():
        maze = envs.load_map(name)
        env = MazeEnv(map=maze)
        env.reset(seed=0)
        cells = envs.valid_starts(maze)
        for _ in range(300):
            r, c = cells[rng.integers(len(cells))].tolist()
            a = int(rng.integers(8))
            env.reset(options={"start": (r, c)})
            _, reward, terminated, _, info = env.step(a)
            dr, dc = ACTIONS[a].tolist()
            rr, cc = r + dr, c + dc
            gr, gc = maze.goal
            if not (0 <= rr < 16 and 0 <= cc < 16):
                want = (-200.0, False, (r, c))
            elif maze.grid[rr, cc]:
                want = (-500.0, True, (r, c))
            elif (rr, cc) == maze.goal:
                want = (500.0, True, (rr, cc))
            else:
                closer = np.hypot(gr - rr, gc - cc) < np.hypot(gr - r, gc - c)
                want = (100.0 if closer else -100.0, False, (rr, cc))
            assert (reward, terminated, tuple(info["position"].tolist())) == want


def test_bad_action_and_arguments() -> None:
    env = _env()
    with pytest.raises(ValueError, match="0..7"):
        env.step(8)
    with pytest.raises(ValueError, match="max_episode_steps"):
        MazeEnv(map=SMALL, max_episode_steps=0)
    with pytest.raises(ValueError, match="render_mode"):
        MazeEnv(map=SMALL, render_mode="human")
    with pytest.raises(ValueError, match="obstacle"):
        env.reset(options={"start": (1, 1)})


def test_potential_shaping_matches_its_formula_and_the_transition_table() -> None:
    from perdpp.envs.exact_success import transitions

    k, g = 100.0, 0.9
    rewards = Rewards(shaping=k, shaping_gamma=g)
    maze = envs.load_map("map3")
    nxt, table = transitions(maze, rewards)
    env = MazeEnv(map=maze, rewards=rewards)
    env.reset(seed=0)
    gr, gc = maze.goal
    rng = np.random.default_rng(1)
    cells = envs.valid_starts(maze)
    for _ in range(300):
        r, c = cells[rng.integers(len(cells))].tolist()
        a = int(rng.integers(8))
        env.reset(options={"start": (r, c)})
        _, reward, terminated, _, info = env.step(a)
        r2, c2 = info["position"].tolist()
        base = {(True, False): -500.0, (True, True): 500.0}.get((terminated, bool(info["success"])), 0.0)
        if not terminated and (r2, c2) == (r, c) and not (0 <= r + ACTIONS[a][0] < 16 and 0 <= c + ACTIONS[a][1] < 16):
            base = -200.0
        after = 0.0 if terminated else g * np.hypot(gr - r2, gc - c2)
        assert reward == pytest.approx(base + k * (np.hypot(gr - r, gc - c) - after), abs=1e-9)
        assert reward == pytest.approx(table[r * 16 + c, a], abs=1e-9)


def test_shaping_pays_nothing_around_a_cycle() -> None:
    # Two cells back and forth, undiscounted (gamma_s = 1): the shaping terms cancel exactly.
    env = _env(rewards=Rewards(shaping=100.0, shaping_gamma=1.0))
    env.reset(options={"start": (2, 0)})
    total = sum(env.step(a)[1] for a in (RIGHT, LEFT, RIGHT, LEFT))
    assert total == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError, match="shaping"):
        Rewards(shaping=-1.0)
