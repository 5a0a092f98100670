"""The reward-optimal reference against a brute force over every deterministic policy on tiny maps."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp import envs
from perdpp.envs import MazeEnv, MazeMap, parse_map
from perdpp.envs.grid_search import UNREACHABLE, bfs_distances
from perdpp.envs.oracle import reward_optimal, value_iteration


def _env_model(maze: MazeMap) -> tuple[list[tuple[int, int]], dict]:
    """Cells reachable from S (goal excluded) and, per (cell, action), (reward, next cell or None), read off the env."""
    dist = bfs_distances(maze.grid, maze.start)
    cells = [
        (r, c)
        for r in range(maze.height)
        for c in range(maze.width)
        if dist[r, c] != UNREACHABLE and (r, c) != maze.goal
    ]
    env = MazeEnv(maze, max_episode_steps=10)
    model = {}
    for cell in cells:
        for a in range(8):
            env.reset(options={"start": cell})
            _, reward, terminated, _, _ = env.step(a)
            nxt = None if terminated else tuple(int(x) for x in env.unwrapped._pos[0])
            model[cell, a] = (float(reward), nxt)
    return cells, model


def _brute_force_value(maze: MazeMap, gamma: float) -> float:
    """max over every deterministic stationary policy of its exact discounted return from S.

    Each policy's values solve (I - gamma P) V = R; an optimal policy of a
    discounted MDP is among the deterministic stationary ones.
    """
    cells, model = _env_model(maze)
    index = {c: i for i, c in enumerate(cells)}
    k = len(cells)
    policies = np.array(list(itertools.product(range(8), repeat=k)), dtype=np.int64)
    p = np.zeros((len(policies), k, k))
    r = np.zeros((len(policies), k))
    for i, cell in enumerate(cells):
        for a in range(8):
            reward, nxt = model[cell, a]
            rows = policies[:, i] == a
            r[rows, i] = reward
            if nxt is not None:
                p[rows, i, index[nxt]] = 1.0
    values = np.linalg.solve(np.eye(k)[None] - gamma * p, r[..., None])[..., 0]
    return float(values[:, index[maze.start]].max())


@st.composite
def _tiny_mazes(draw) -> MazeMap:
    """4x4 maps with at most 5 free cells besides the goal (8^5 policies)."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    while True:
        n_free = int(rng.integers(3, 7))
        free = rng.permutation(16)[:n_free]
        grid = np.ones((4, 4), bool)
        grid.ravel()[free] = False
        start, goal = divmod(int(free[0]), 4), divmod(int(free[1]), 4)
        if bfs_distances(grid, start)[goal] != UNREACHABLE:
            return MazeMap("tiny", grid, start, goal)


def _discounted(maze: MazeMap, actions: list[int], gamma: float, repeat_from: int | None) -> float:
    """Discounted return of an action sequence replayed in the env; a loop is unrolled for 2000 moves."""
    env = MazeEnv(maze, max_episode_steps=10**6)
    env.reset()
    seq = list(actions)
    if repeat_from is not None:
        cycle = seq[repeat_from:]
        while len(seq) < 2000:
            seq += cycle
    total, disc = 0.0, 1.0
    for a in seq:
        _, reward, terminated, _, _ = env.step(a)
        total += disc * reward
        disc *= gamma
        if terminated:
            break
    return total


@settings(max_examples=20, deadline=None)
@given(maze=_tiny_mazes(), gamma=st.sampled_from([0.5, 0.8, 0.9, 0.95]))
def test_value_matches_brute_force_and_the_path_earns_it(maze: MazeMap, gamma: float) -> None:
    ref = reward_optimal(maze, gamma)
    assert ref.value == pytest.approx(_brute_force_value(maze, gamma), abs=1e-6)
    repeat = None if not ref.loops else len(ref.actions) - ref.cycle_length
    assert _discounted(maze, ref.actions, gamma, repeat) == pytest.approx(ref.value, abs=1e-6)


def test_open_map_by_hand() -> None:
    # One closer move to the goal's neighbour, then the goal: 100 + gamma * 500.
    maze = parse_map("S...\n....\n..G.\n....\n")
    ref = reward_optimal(maze, 0.5)
    assert ref.outcome == "goal" and ref.length == 2 and ref.turns == 0
    assert ref.value == pytest.approx(100 + 0.5 * 500) and ref.reward_sum == 600.0
    assert ref.path == [(0, 0), (1, 1), (2, 2)]
    # at gamma 0.8 every closer move is worth 500, as much as the goal: the tie goes to the goal soonest
    assert reward_optimal(maze, 0.8).length == 2


def test_high_gamma_loops_and_exploration_ceiling() -> None:
    # at gamma 0.95 stepping away (-100) and back (+100) forever pays more than finishing
    maze = envs.load_map("map1-v0")
    ref = reward_optimal(maze, 0.95)
    assert ref.loops and ref.outcome == "loop" and ref.length is None and ref.cycle_length >= 2
    assert ref.path[-1] in ref.path[:-1]
    # the figures an independent value iteration found on this map: 21-24 moves at 0.8, 37-42 at 0.9
    assert 21 <= reward_optimal(maze, 0.8).length <= 24
    assert 37 <= reward_optimal(maze, 0.9).length <= 42


def test_success_with_exploration_matches_a_replay_estimate() -> None:
    maze = envs.load_map("map3")
    ref = reward_optimal(maze, 0.9, epsilon=0.05)
    # epsilon 0: the deterministic greedy path reaches the goal, well within 100 moves
    assert reward_optimal(maze, 0.9, epsilon=0.0).success_with_exploration == pytest.approx(1.0)
    # Monte Carlo through the env itself, 4000 episodes: within 4 standard errors of the exact value
    _, q = value_iteration(maze, 0.9)
    from perdpp.envs.exact_success import transitions
    from perdpp.envs.oracle import greedy_actions

    policy = greedy_actions(q, transitions(maze)[0])
    rng = np.random.default_rng(0)
    env = MazeEnv(maze, max_episode_steps=100)
    wins, episodes = 0, 4000
    for _ in range(episodes):
        env.reset()
        while True:
            r, c = (int(x) for x in env.unwrapped._pos[0])
            a = int(rng.integers(8)) if rng.random() < 0.05 else int(policy[r * maze.width + c])
            _, _, terminated, truncated, info = env.step(a)
            if terminated or truncated:
                wins += bool(info["success"])
                break
    se = np.sqrt(ref.success_with_exploration * (1 - ref.success_with_exploration) / episodes)
    assert abs(wins / episodes - ref.success_with_exploration) < 4 * se + 1e-9


@pytest.mark.parametrize("gamma", [1.0, -0.1])
def test_bad_gamma(gamma: float) -> None:
    with pytest.raises(ValueError, match="gamma"):
        reward_optimal(parse_map("S...\n....\n....\n...G\n"), gamma)
