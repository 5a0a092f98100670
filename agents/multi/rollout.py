"""Greedy joint episodes with the shared Q-networks: what the end-of-epoch evaluation records."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from perdpp import envs
from perdpp.agents import mlp
from perdpp.agents.learner import Learner
from perdpp.envs.multi import MultiMazeEnv


def stack_obs(obs: dict[str, np.ndarray], agents: Sequence[str], out: np.ndarray) -> None:
    """Write the observations of ``agents`` (those present in ``obs``) into rows of ``out [k, D]``."""
    for i, a in enumerate(agents):
        if a in obs:
            out[i] = obs[a]


def greedy_episode(learner: Learner, slot: int, env: MultiMazeEnv) -> dict[str, Any]:
    """One greedy episode of seed slot ``slot`` on ``env`` (reset with no seed: a fixed task).

    Returns ``joint_success``, per agent ``success`` / ``length`` (moves made until the
    agent was done or the episode ended) / ``turns`` / ``path`` (cells, start included),
    and ``conflicts`` (moves other agents blocked, summed over agents).
    """
    names = env.possible_agents
    k = len(names)
    obs_d, infos = env.reset()
    obs = np.zeros((k, env.observation_space(names[0]).shape[0]), np.float32)
    stack_obs(obs_d, names, obs)
    paths = [[infos[a]["position"].tolist()] for a in names]
    acts: list[list[int]] = [[] for _ in names]
    success = [False] * k
    conflicts = 0
    params = [p[slot : slot + 1] for p in learner.params]
    while env.agents:
        greedy = seed_q(params, obs).argmax(axis=1)
        live = list(env.agents)
        obs_d, _, _, _, infos = env.step({a: int(greedy[names.index(a)]) for a in live})
        stack_obs(obs_d, names, obs)
        for a in live:
            i = names.index(a)
            acts[i].append(int(greedy[i]))
            paths[i].append(infos[a]["position"].tolist())
            success[i] = infos[a]["success"]
            conflicts += int(infos[a]["blocked"])
    return {
        "joint_success": all(success),
        "success": success,
        "length": [len(a) for a in acts],
        "turns": [envs.count_turns(a) for a in acts],
        "path": paths,
        "conflicts": conflicts,
    }


def seed_q(params: Sequence[torch.Tensor], obs: np.ndarray) -> np.ndarray:
    """Q-values ``[k, A]`` of one seed's network (parameters with a leading axis of 1) on ``obs [k, D]``."""
    q, _ = mlp.forward_params(params, np.ascontiguousarray(obs, np.float32)[None])
    return q[0]
