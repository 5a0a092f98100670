"""A small maze the integration tests' learners solve in a few thousand steps."""

from __future__ import annotations

import gymnasium as gym

from perdpp import envs

# 6x6, start top-left, goal bottom-right, oracle path 6 moves: small enough
# that DQN reaches the goal within a few thousand env steps.
SMALL_MAZE = """\
S.....
..#...
.#....
...#..
....#.
.....G
"""


def small_maze_env(max_episode_steps: int = 30) -> gym.Env:
    """``perdpp/Maze-v0`` on :data:`SMALL_MAZE` (fixed start), episodes of <= ``max_episode_steps``."""
    return gym.make(
        "perdpp/Maze-v0", map=envs.parse_map(SMALL_MAZE, name="small6"), max_episode_steps=max_episode_steps
    )


def greedy_reaches_goal(act, env: gym.Env, max_steps: int = 30) -> bool:
    """One greedy episode from the start with ``act(obs) -> action``; True if it ends at the goal."""
    obs, _ = env.reset(seed=0)
    for _ in range(max_steps):
        obs, _, terminated, truncated, info = env.step(act(obs))
        if terminated or truncated:
            return bool(info["success"])
    return False
