"""The PettingZoo multi-agent maze as the training loop's task env: ``[S, k]`` arrays and an active mask.

Seed slot s owns one ``envs.multi.MultiMazeEnv``; agent i's arrays sit at ``[s, i]``
(slot order = ``possible_agents``). An agent that is done (goal, obstacle or
truncated) sits out the rest of the joint episode (``acting`` False); when every agent
is done the joint episode ends and the env is reset at once, so ``state`` holds the new
starts. Besides the loop's own epoch fields this env keeps the joint metrics
(:class:`agents.multi.metrics.JointLog`) and builds :class:`MultiRunResult`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from perdpp import envs
from perdpp.agents.collect import N_ACTIONS
from perdpp.agents.config import ExperimentConfig
from perdpp.agents.learner import Learner
from perdpp.agents.multi.metrics import JointLog
from perdpp.agents.multi.result import MultiRunResult
from perdpp.agents.multi.rollout import greedy_episode, stack_obs
from perdpp.agents.seeds import STREAM_ENV, stream_seed
from perdpp.agents.task_env import EnvStep
from perdpp.envs.multi import MultiMap, MultiMazeEnv, load_multi_map, obs_size


def multi_map_of(cfg: ExperimentConfig) -> MultiMap:
    """The multi-agent task a config names: ``env.map`` with ``env.agents`` and ``env.placement_seed``.

    Raises ValueError when ``env.kind`` is not ``multi``, or for a bad map or agent count.
    """
    if cfg.env.kind != "multi":
        raise ValueError(f"config key env.kind: multi-agent training needs env.kind=multi, got {cfg.env.kind!r}")
    return load_multi_map(cfg.env.map, cfg.env.agents or None, cfg.env.placement_seed)


class MultiTask:
    """k parameter-sharing agents per seed on the multi-agent maze (see the module docstring)."""

    n_actions = N_ACTIONS
    cells = True

    def __init__(self, cfg: ExperimentConfig, num_seeds: int) -> None:
        self.cfg = cfg
        self.maze = multi_map_of(cfg)
        self.num_seeds = num_seeds
        self.k = n = self.maze.num_agents
        limit = cfg.env.max_episode_steps
        if cfg.env.random_start:
            self.envs = [
                MultiMazeEnv(self.maze.agent_maze(0), k=n, placement_seed=None, max_episode_steps=limit)
                for _ in range(num_seeds)
            ]
        else:
            self.envs = [MultiMazeEnv(self.maze, max_episode_steps=limit) for _ in range(num_seeds)]
        self.eval_envs = [MultiMazeEnv(self.maze, max_episode_steps=limit) for _ in range(num_seeds)]
        self.names = self.envs[0].possible_agents
        self.slot_of = {name: i for i, name in enumerate(self.names)}
        self.obs_dim = obs_size(n)
        self.oracle = [envs.solve(self.maze.agent_maze(i)) for i in range(n)]
        self.active = np.ones((num_seeds, n), bool)
        self.obs = np.zeros((num_seeds, n, self.obs_dim), np.float32)
        self.joint = JointLog(num_seeds, n)

    def reset(self, seeds: Sequence[int]) -> np.ndarray:
        for s, (seed, env) in enumerate(zip(seeds, self.envs)):
            o, _ = env.reset(seed=stream_seed(seed, STREAM_ENV) % (2**32))
            stack_obs(o, self.names, self.obs[s])
        return self.obs

    def step(self, actions: np.ndarray) -> EnvStep:
        num, n, joint = self.num_seeds, self.k, self.joint
        acting = self.active.copy()
        real_next = self.obs.copy()
        reward = np.zeros((num, n))
        terminated = np.zeros((num, n), bool)
        truncated = np.zeros((num, n), bool)
        step_reward = np.zeros(num)
        ended = np.zeros(num, bool)
        success = np.zeros(num, bool)
        restarts: dict[int, dict[str, np.ndarray]] = {}
        for s, env in enumerate(self.envs):
            live = env.agents
            o, r, te, tr, info = env.step({name: int(actions[s, self.slot_of[name]]) for name in live})
            for name in live:
                i = self.slot_of[name]
                real_next[s, i] = o[name]
                reward[s, i] = r[name]
                terminated[s, i], truncated[s, i] = te[name], tr[name]
                joint.moved(s, i, info[name])
                self.active[s, i] = not (te[name] or tr[name])
            joint.agent_steps[s] += len(live)
            step_reward[s] = sum(r.values())
            if not env.agents:  # the joint episode ended: record it, start the next one
                ended[s] = True
                success[s] = joint.episode_ended(s)
                restarts[s] = env.reset()[0]
                self.active[s] = True
        state = real_next  # the state each agent acts from next: a new start where a joint episode ended
        if restarts:
            state = real_next.copy()
            for s, o in restarts.items():
                stack_obs(o, self.names, state[s])
        self.obs = state
        return EnvStep(state, real_next, reward, terminated, truncated, acting, step_reward, ended, success)

    def greedy(self, learner: Learner) -> list[dict[str, Any]]:
        out = []
        for s, env in enumerate(self.eval_envs):
            g = greedy_episode(learner, s, env)
            out.append(
                {
                    "success": g["joint_success"],
                    "length": int(sum(g["length"])),
                    "turns": int(sum(g["turns"])),
                    "path": g["path"],
                    "agent_success": list(g["success"]),
                    "agent_length": g["length"],
                    "conflicts": g["conflicts"],
                    "curve": {"greedy_agent_success": list(g["success"]), "greedy_conflicts": g["conflicts"]},
                }
            )
        return out

    def close_epoch(self, episodes: np.ndarray) -> list[dict[str, Any]]:
        return self.joint.close(episodes)

    def result(
        self,
        i: int,
        common: dict[str, Any],
        greedy: dict[str, Any],
        best: dict[str, Any] | None,
        curve: list[dict[str, Any]],
        final_window: int,
    ) -> MultiRunResult:
        g, b = greedy, best
        optima = [int(sol.length) for sol in self.oracle]
        window = curve[-final_window:]
        common = dict(common)
        fin = common.pop("final_success")
        return MultiRunResult(
            **common,
            map=self.maze.name,
            map_digest=self.maze.digest(),
            k=self.k,
            placement_seed=self.maze.placement_seed,
            final_joint_success=fin,
            final_agent_success=float(np.mean([e["agent_success_rate"] for e in window])),
            final_conflicts_per_episode=float(np.mean([e["conflicts_per_episode"] for e in window])),
            greedy_joint_success=g["success"],
            greedy_agent_success=list(g["agent_success"]),
            greedy_conflicts=g["conflicts"],
            path_lengths=[length if ok else None for length, ok in zip(g["agent_length"], g["agent_success"])],
            sum_path_length=g["length"] if g["success"] else None,
            sum_turns=g["turns"] if g["success"] else None,
            optimal_lengths=optima,
            sum_optimal_length=int(sum(optima)),
            sum_optimal_turns=int(sum(sol.turns for sol in self.oracle)),
            best_sum_path_length=b["length"] if b else None,
            best_sum_turns=b["turns"] if b else None,
            best_epoch=b["epoch"] if b else None,
            agent_steps=int(self.joint.agent_steps[i]),
            final_paths=g["path"],
        )
