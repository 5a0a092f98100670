"""What the training loop sees of a task: ``[S, k]`` arrays and an active-agent mask.

A task env serves the S seeds of a lockstep group, each with k agents (single-agent
maze: k = 1). Every env step it takes actions ``[S, k]`` and gives an :class:`EnvStep`;
at an epoch's end it runs the greedy evaluation and hands over the epoch's
task-specific curve fields; at the run's end it builds each seed's result. The
single-agent maze is :class:`MazeTask` here; the multi-agent one is
:class:`agents.multi.env.MultiTask`, a Gymnasium task's
:class:`agents.gym_task.GymTaskEnv`. ``agents.tasks`` says which a configuration uses.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from gymnasium.vector import AutoresetMode

from perdpp import envs
from perdpp.agents.collect import N_ACTIONS
from perdpp.agents.config import ExperimentConfig
from perdpp.agents.learner import Learner
from perdpp.agents.result import RunResult
from perdpp.agents.seeds import STREAM_ENV, stream_seed


@dataclass
class EnvStep:
    """One env step of a lockstep group (S seeds, k agents each).

    ``state`` ``[S, k, D]``: what each agent acts from next (a new episode's start where
    one ended); ``real_next`` ``[S, k, D]``: the state each agent reached (the true final
    observation at an episode end); ``reward``, ``terminated``, ``truncated``, ``acting``
    ``[S, k]`` (``acting``: the agents that moved this step; the others add nothing).
    Per seed ``[S]``: ``step_reward`` (this step's reward summed over its agents),
    ``ended`` (its episode, joint with k > 1, ended) and ``success`` (whether that
    episode reached the goal, every agent's with k > 1; None when no episode ended).
    """

    state: np.ndarray
    real_next: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    acting: np.ndarray
    step_reward: np.ndarray
    ended: np.ndarray
    success: np.ndarray | None


class TaskEnv(Protocol):
    """The env side of the training loop (see the module docstring)."""

    num_seeds: int
    k: int
    obs_dim: int
    n_actions: int  # actions 0 .. n_actions - 1 of every agent
    cells: bool  # observations start with the maze's goal offset (the sampler diagnostics' start_cells)

    def reset(self, seeds: Sequence[int]) -> np.ndarray:
        """Start every seed's first episode; observations ``[S, k, D]`` float32."""
        ...

    def step(self, actions: np.ndarray) -> EnvStep:
        """Step every seed with actions ``[S, k]``."""
        ...

    def greedy(self, learner: Learner) -> list[dict[str, Any]]:
        """One greedy episode per seed: ``success``, ``length``, ``turns``, ``path`` and ``curve``
        (task-specific curve fields of that rollout)."""
        ...

    def close_epoch(self, episodes: np.ndarray) -> list[dict[str, Any]]:
        """This epoch's task-specific curve fields per seed (``episodes [S]`` ended in it); resets them."""
        ...

    def result(
        self,
        i: int,
        common: dict[str, Any],
        greedy: dict[str, Any],
        best: dict[str, Any] | None,
        curve: list[dict[str, Any]],
        final_window: int,
    ) -> Any:
        """Seed slot ``i``'s result from the fields every task has (``common``) and its own."""
        ...


class MazeTask:
    """The paper's maze, one agent per seed: one ``envs.MazeVectorEnv`` with an env per seed."""

    k = 1
    n_actions = N_ACTIONS
    cells = True

    def __init__(self, cfg: ExperimentConfig, num_seeds: int) -> None:
        self.cfg = cfg
        self.maze = envs.load_map(cfg.env.map)
        self.oracle = envs.solve(self.maze)
        self.num_seeds = num_seeds
        self.env = envs.MazeVectorEnv(
            num_seeds,
            map=self.maze,
            max_episode_steps=cfg.env.max_episode_steps,
            random_start=cfg.env.random_start,
            autoreset_mode=AutoresetMode.SAME_STEP,
            rewards=task_rewards(cfg),
        )
        self.eval_env = envs.MazeVectorEnv(
            num_seeds, map=self.maze, max_episode_steps=cfg.env.max_episode_steps, autoreset_mode=AutoresetMode.DISABLED
        )
        self.obs_dim = int(self.env.single_observation_space.shape[0])
        self._acting = np.ones((num_seeds, 1), bool)

    def reset(self, seeds: Sequence[int]) -> np.ndarray:
        obs, _ = self.env.reset(seed=[stream_seed(s, STREAM_ENV) % (2**32) for s in seeds])
        return obs.reshape(self.num_seeds, 1, self.obs_dim)

    def step(self, actions: np.ndarray) -> EnvStep:
        s, d = self.num_seeds, self.obs_dim
        next_obs, reward, terminated, truncated, info = self.env.step(actions.reshape(s))
        done = terminated | truncated
        real_next = next_obs
        if done.any():  # SAME_STEP autoreset: next_obs holds the new episode's start
            real_next = next_obs.copy()
            real_next[done] = info["final_obs"][done]
        return EnvStep(
            next_obs.reshape(s, 1, d),
            real_next.reshape(s, 1, d),
            reward.reshape(s, 1),
            terminated.reshape(s, 1),
            truncated.reshape(s, 1),
            self._acting,
            reward,
            done,
            info["final_info"]["success"] if done.any() else None,
        )

    def greedy(self, learner: Learner) -> list[dict[str, Any]]:
        return [{**g, "curve": {}} for g in greedy_rollouts(learner.q_values, self.eval_env)]

    def close_epoch(self, episodes: np.ndarray) -> list[dict[str, Any]]:
        return [{} for _ in range(self.num_seeds)]

    def result(
        self,
        i: int,
        common: dict[str, Any],
        greedy: dict[str, Any],
        best: dict[str, Any] | None,
        curve: list[dict[str, Any]],
        final_window: int,
    ) -> RunResult:
        g, b, oracle = greedy, best, self.oracle
        return RunResult(
            **common,
            map=self.cfg.env.map,
            map_digest=self.maze.digest(),
            greedy_success=g["success"],
            path_length=g["length"] if g["success"] else None,
            turns=g["turns"] if g["success"] else None,
            best_path_length=b["length"] if b else None,
            best_turns=b["turns"] if b else None,
            best_epoch=b["epoch"] if b else None,
            optimal_length=int(oracle.length),
            optimal_turns=int(oracle.turns),
            final_path=g["path"],
            best_path=b["path"] if b else None,
            optimal_path=[[int(r), int(c)] for r, c in oracle.path],
        )


def task_rewards(cfg: ExperimentConfig) -> envs.Rewards:
    """The env's rewards under ``env.reward``: the paper's, or potential-based shaping at the agent's discount."""
    if cfg.env.reward == "potential":
        return envs.Rewards(shaping=envs.Rewards().closer, shaping_gamma=cfg.agent.gamma)
    return envs.Rewards()


def greedy_rollouts(
    q_values: Callable[[np.ndarray], tuple[np.ndarray, Any]],
    env: envs.MazeVectorEnv,
    reset_seed: list[int] | None = None,
) -> list[dict[str, Any]]:
    """One greedy episode per seed: success, moves (``length``), turns, path (cells) and ``cycle``.

    ``cycle``: the rollout failed after entering a cell twice. The observation is a
    function of the cell alone, so the greedy policy is then caught in a loop it never
    leaves (a move into a wall that keeps the agent in place is a loop of length 1).

    ``q_values(obs [S, 1, obs_dim]) -> (q [S, 1, actions], _)`` is the batched Q-network
    (``Learner.q_values`` during training, ``agents.mlp.forward_params`` over saved parameters in
    :func:`agents.evaluate`); ``env`` has one env per seed and no autoreset, and is
    reset with ``reset_seed`` (the map's start unless it draws random starts).
    """
    s = env.num_envs
    obs, info = env.reset(seed=reset_seed)
    paths = [[[int(r), int(c)]] for r, c in info["position"]]
    acts: list[list[int]] = [[] for _ in range(s)]
    done = np.zeros(s, bool)
    success = np.zeros(s, bool)
    for _ in range(env.max_episode_steps):
        q, _ = q_values(np.ascontiguousarray(obs, np.float32)[:, None])
        a = np.asarray(q)[:, 0].argmax(axis=1)
        obs, _, term, trunc, info = env.step(a)
        for i in np.flatnonzero(~done):
            paths[i].append([int(info["position"][i, 0]), int(info["position"][i, 1])])
            acts[i].append(int(a[i]))
        success |= ~done & info["success"]
        done |= term | trunc
        if done.all():
            break
    return [
        {
            "success": bool(success[i]),
            "length": len(acts[i]),
            "turns": envs.count_turns(acts[i]),
            "path": paths[i],
            "cycle": not success[i] and len({tuple(c) for c in paths[i]}) < len(paths[i]),
        }
        for i in range(s)
    ]
