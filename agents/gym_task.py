"""A Gymnasium task as the training loop's task env (``env.kind = "gym"``, ``env.map`` the id).

Seed slot s owns one env made by ``gymnasium.make`` (with the id's registered
``TimeLimit``: ``env.max_episode_steps`` does not apply), one agent (k = 1).
Seeding follows Gymnasium's: the env is reset with ``seed=`` the seed's own env stream
(``agents.seeds.STREAM_ENV``) on its first reset only; later episodes continue the
env's generator. A seed's run is so the same alone and in any lockstep group.

Episode ends reset the env at once (the state acted from next is the new start; the
true final observation is ``real_next``). ``terminated`` and ``truncated`` are the env's:
a truncation (the time limit) bootstraps the TD target from the final observation, a
termination does not.

Evaluation after each epoch: one greedy episode per seed on a second env, reset every
time with the seed's evaluation stream (``STREAM_EVAL``), so every epoch starts the same
state; its return and length are the curve's ``greedy_return`` / ``greedy_length``. A
greedy episode of an id without a time limit (MinAtar's) is cut at
``envs.gym_spec.UNLIMITED_EVAL_STEPS``. Observations of any shape reach the learner
flattened to float32 (a boolean one as 0/1).
With ``train.eval_episodes`` = E > 0, :meth:`GymTaskEnv.evaluate` runs E greedy episodes per
seed after training on the evaluation env: the first reset with the seed's evaluation
stream, the later ones continuing the env's generator.
The result is :class:`agents.gym_result.GymRunResult`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from perdpp.agents.config import ExperimentConfig
from perdpp.agents.gym_result import RETURN_WINDOW, GymRunResult
from perdpp.agents.learner import Learner
from perdpp.agents.seeds import STREAM_ENV, STREAM_EVAL, stream_seed
from perdpp.agents.task_env import EnvStep
from perdpp.envs.gym_spec import GymTask, load_gym_task, make_env


def gym_task_of(cfg: ExperimentConfig) -> GymTask:
    """The Gymnasium task a config names (``env.map`` with ``env.kind = "gym"``); ``ValueError`` otherwise."""
    if cfg.env.kind != "gym":
        raise ValueError(f"config key env.kind: a Gymnasium task needs env.kind=gym, got {cfg.env.kind!r}")
    return load_gym_task(cfg.env.map)


class GymTaskEnv:
    """S Gymnasium envs of one id, one agent each (see the module docstring)."""

    k = 1
    cells = False  # observations are not maze cells: no start-cell diagnostic

    def __init__(self, cfg: ExperimentConfig, num_seeds: int) -> None:
        self.cfg = cfg
        self.task = gym_task_of(cfg)
        self.num_seeds = num_seeds
        self.obs_dim = self.task.obs_dim
        self.obs_dtype = np.bool_ if self.task.obs_bool else np.float32  # how the replay stores observations
        self.obs_shape = self.task.obs_shape  # what a convolutional network sees (agent.network)
        self.n_actions = self.task.n_actions
        self.envs = [make_env(self.task) for _ in range(num_seeds)]
        self.eval_envs = [make_env(self.task) for _ in range(num_seeds)]
        self.eval_seeds: list[int] = []
        self._acting = np.ones((num_seeds, 1), bool)
        self._no_success = np.zeros(num_seeds, bool)
        self._running = np.zeros(num_seeds)  # each seed's return so far in its current training episode
        self._recent: list[deque[float]] = [deque(maxlen=RETURN_WINDOW) for _ in range(num_seeds)]
        self._evaluation: list[np.ndarray] = []  # per seed, the returns of the final evaluation episodes

    def _obs(self, o: Any) -> np.ndarray:
        return np.asarray(o, np.float32).reshape(self.obs_dim)

    def reset(self, seeds: Sequence[int]) -> np.ndarray:
        obs = np.zeros((self.num_seeds, 1, self.obs_dim), np.float32)
        for s, (seed, env) in enumerate(zip(seeds, self.envs)):
            obs[s, 0] = self._obs(env.reset(seed=stream_seed(seed, STREAM_ENV) % (2**32))[0])
        self.eval_seeds = [stream_seed(seed, STREAM_EVAL) % (2**32) for seed in seeds]
        return obs

    def step(self, actions: np.ndarray) -> EnvStep:
        num, start = self.num_seeds, self.task.action_start
        real_next = np.zeros((num, 1, self.obs_dim), np.float32)
        reward = np.zeros(num)
        terminated = np.zeros(num, bool)
        truncated = np.zeros(num, bool)
        state = real_next
        for s, env in enumerate(self.envs):
            o, r, te, tr, _ = env.step(int(actions[s, 0]) + start)
            real_next[s, 0] = self._obs(o)
            reward[s], terminated[s], truncated[s] = float(r), bool(te), bool(tr)
        done = terminated | truncated
        self._running += reward
        if done.any():
            state = real_next.copy()
            for s in np.flatnonzero(done):
                state[s, 0] = self._obs(self.envs[s].reset()[0])
                self._recent[s].append(float(self._running[s]))
                self._running[s] = 0.0
        return EnvStep(
            state,
            real_next,
            reward.reshape(num, 1),
            terminated.reshape(num, 1),
            truncated.reshape(num, 1),
            self._acting,
            reward,
            done,
            self._no_success if done.any() else None,
        )

    def greedy(self, learner: Learner) -> list[dict[str, Any]]:
        num, start = self.num_seeds, self.task.action_start
        obs = np.zeros((num, 1, self.obs_dim), np.float32)
        for s, env in enumerate(self.eval_envs):
            obs[s, 0] = self._obs(env.reset(seed=self.eval_seeds[s])[0])
        ret = np.zeros(num)
        length = np.zeros(num, np.int64)
        done = np.zeros(num, bool)
        cap = self.task.eval_step_limit
        while not done.all():
            q, _ = learner.q_values(obs)
            a = np.asarray(q)[:, 0].argmax(axis=1)
            for s in np.flatnonzero(~done):
                o, r, te, tr, _ = self.eval_envs[s].step(int(a[s]) + start)
                obs[s, 0] = self._obs(o)
                ret[s] += float(r)
                length[s] += 1
                done[s] = te or tr or length[s] >= cap
        return [
            {
                "success": None,
                "length": int(length[s]),
                "turns": None,
                "path": [],
                "return": float(ret[s]),
                "curve": {"greedy_return": float(ret[s]), "greedy_length": int(length[s])},
            }
            for s in range(num)
        ]

    def evaluate(self, learner: Learner, episodes: int) -> None:
        """``episodes`` greedy episodes per seed on the evaluation envs (module docstring); kept for the result."""
        num, start = self.num_seeds, self.task.action_start
        returns = np.zeros((num, episodes))
        obs = np.zeros((num, 1, self.obs_dim), np.float32)
        for s, env in enumerate(self.eval_envs):
            obs[s, 0] = self._obs(env.reset(seed=self.eval_seeds[s])[0])
        done_eps = np.zeros(num, np.int64)
        length = np.zeros(num, np.int64)
        cap = self.task.eval_step_limit
        while (done_eps < episodes).any():
            q, _ = learner.q_values(obs)
            a = np.asarray(q)[:, 0].argmax(axis=1)
            for s in np.flatnonzero(done_eps < episodes):
                env = self.eval_envs[s]
                o, r, te, tr, _ = env.step(int(a[s]) + start)
                returns[s, done_eps[s]] += float(r)
                length[s] += 1
                if te or tr or length[s] >= cap:
                    done_eps[s] += 1
                    length[s] = 0
                    if done_eps[s] < episodes:
                        o = env.reset()[0]
                obs[s, 0] = self._obs(o)
        self._evaluation = list(returns)

    def close_epoch(self, episodes: np.ndarray) -> list[dict[str, Any]]:
        return [
            {"success_rate": None, "start_cells": None, **({} if int(e) else {"mean_return": None})} for e in episodes
        ]

    def result(
        self,
        i: int,
        common: dict[str, Any],
        greedy: dict[str, Any],
        best: dict[str, Any] | None,
        curve: list[dict[str, Any]],
        final_window: int,
    ) -> GymRunResult:
        common = dict(common)
        common.pop("final_success")
        common.pop("convergence_epoch")
        window = curve[-final_window:]
        returns = [e["mean_return"] for e in window if e["mean_return"] is not None]
        greedy_returns = [e["greedy_return"] for e in curve]
        best_return = max(greedy_returns)
        return GymRunResult(
            **common,
            map=self.task.id,
            map_digest=self.task.digest(),
            final_return=float(np.mean(returns)) if returns else None,
            final_episodes=int(sum(e["episodes"] for e in window)),
            episodes=int(sum(e["episodes"] for e in curve)),
            greedy_return=greedy["return"],
            greedy_length=greedy["length"],
            best_greedy_return=best_return,
            best_epoch=greedy_returns.index(best_return) + 1,
            max_episode_steps=self.task.max_episode_steps,
            obs_dim=self.obs_dim,
            n_actions=self.n_actions,
            last100_return=float(np.mean(self._recent[i])) if self._recent[i] else None,
            eval_return=float(np.mean(self._evaluation[i])) if self._evaluation else None,
            eval_return_std=float(np.std(self._evaluation[i])) if self._evaluation else None,
            eval_episodes=len(self._evaluation[i]) if self._evaluation else 0,
        )
