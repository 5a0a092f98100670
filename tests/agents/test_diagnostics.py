"""The per-epoch diagnostics of every run's curve, each against a direct computation."""

from __future__ import annotations

import numpy as np
import torch

from perdpp import agents, envs
from perdpp.agents import qnet
from perdpp.agents.elastic import ClusterBank
from perdpp.agents.learner import Learner
from perdpp.agents.metrics import EpochLog
from perdpp.agents.task_env import greedy_rollouts
from perdpp.agents.value_probe import ValueProbe
from perdpp.bench.commands.export import DIAGNOSTIC_COLUMNS

SMALL = {
    "env.max_episode_steps": 30,
    "train.epochs": 3,
    "train.epoch_steps": 200,
    "agent.learning_starts": 100,
    "agent.eps_decay_steps": 400,
    "agent.target_period": 50,
}
DIAGNOSTICS = ("q_mean_abs", "q_max_abs", "target_gap", "td_mean_abs", "cap_share", "clusters", "greedy_cycle")


def test_value_probe_matches_direct_forward() -> None:
    cfg = agents.build("dqn", None, {}).agent
    learner = Learner(cfg, [0, 1], 10, 8)
    learner.target_flat.mul_(0.5)  # a target net that differs from the online one
    probe = ValueProbe(2, 1, 10, 4)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(3, 2, 1, 10)).astype(np.float32)
    acting = np.ones((3, 2, 1), bool)
    acting[1, 1, 0] = False  # seed 1 did not act at step 1: its state is left out
    for t in range(3):
        probe.visit(obs[t], acting[t])
    out = probe.close(learner)
    for s in range(2):
        rows = [obs[t, s, 0] for t in range(3) if acting[t, s, 0]]
        x = torch.from_numpy(np.stack(rows))[None]
        one = [p[s : s + 1] for p in learner.params]
        tgt = [p[s : s + 1] for p in learner.target]
        q, qt = qnet.forward(one, x)[0][0], qnet.forward(tgt, x)[0][0]
        assert np.isclose(out[s]["q_mean_abs"], float(q.abs().mean()), rtol=1e-6)
        assert np.isclose(out[s]["q_max_abs"], float(q.abs().max()), rtol=1e-6)
        assert np.isclose(out[s]["target_gap"], float((q - qt).abs().mean()), rtol=1e-6)
        assert out[s]["target_gap"] > 0
    assert probe.close(learner) == [dict.fromkeys(("q_mean_abs", "q_max_abs", "target_gap"))] * 2  # reset


def test_epoch_log_td_and_cap_share() -> None:
    log = EpochLog(2, 4)
    log.stored(np.array([0, 0, 0, 1]), np.array([4, 1, 4, 2]))
    log.loss(np.array([1.0, 2.0]), np.array([[1.0, 3.0], [0.0, 0.0]]))
    log.loss(np.array([3.0, 2.0]), np.array([[3.0, 5.0], [2.0, 2.0]]))
    rows = log.close()
    assert rows[0]["cap_share"] == 2 / 3 and rows[1]["cap_share"] == 0.0
    assert rows[0]["td_mean_abs"] == 3.0 and rows[1]["td_mean_abs"] == 1.0
    assert rows[0]["loss"] == 2.0
    empty = log.close()
    assert empty[0]["cap_share"] is None and empty[0]["td_mean_abs"] is None


def test_cluster_count_of_a_fit() -> None:
    rng = np.random.default_rng(1)
    centres = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    pts = np.concatenate([c + 0.1 * rng.normal(size=(10, 2)) for c in centres])
    bank = ClusterBank(1, 2, bank_size=30, min_cluster_size=5, refit_every=1000)
    for p in pts:
        bank.push(torch.tensor(p[None], dtype=torch.float32))
    bank.refit()
    labels = bank.fit_labels.numpy()[0]
    assert bank.clusters[0] == len(set(labels[labels >= 0])) == 3


def test_greedy_cycle_flag() -> None:
    maze = envs.load_map("map1")
    env = envs.MazeVectorEnv(1, map=maze, max_episode_steps=20)

    def always(action: int):
        def q_values(obs: torch.Tensor) -> tuple[torch.Tensor, None]:
            q = torch.zeros(obs.shape[0], 1, 8)
            q[:, 0, action] = 1.0
            return q, None

        return q_values

    # Some fixed action from the start walks into a wall or the border: the agent stays, a loop of length 1.
    flags = [greedy_rollouts(always(a), env)[0] for a in range(8)]
    assert any(f["cycle"] for f in flags)
    for f in flags:
        cells = [tuple(c) for c in f["path"]]
        assert f["cycle"] == (not f["success"] and len(set(cells)) < len(cells))


def test_diagnostics_in_every_curve_row(small_map: str) -> None:
    for agent in ("dqn", "elastic"):
        r = agents.train(agents.build(agent, None, {**SMALL, "env.map": small_map}), [0])[0]
        for row in r.curve:
            assert set(DIAGNOSTICS) <= set(row)
            assert set(DIAGNOSTIC_COLUMNS) <= set(row)  # what perdpp export writes to curves.csv
        last = r.curve[-1]
        assert last["q_max_abs"] >= last["q_mean_abs"] > 0 and last["td_mean_abs"] > 0
        assert isinstance(last["greedy_cycle"], bool)
        if agent == "dqn":
            assert last["cap_share"] == 1.0 and last["clusters"] is None
        else:
            assert 0.0 <= last["cap_share"] <= 1.0 and last["clusters"] >= 0


def test_potential_reward_reaches_the_training_env(small_map: str) -> None:
    from perdpp.agents.task_env import MazeTask

    cfg = agents.build("dqn", None, {**SMALL, "env.map": small_map, "env.reward": "potential", "agent.gamma": 0.8})
    task = MazeTask(cfg, 1)
    assert task.env.rewards == envs.Rewards(shaping=100.0, shaping_gamma=0.8)
    paper = agents.build("dqn", None, {**SMALL, "env.map": small_map})
    assert MazeTask(paper, 1).env.rewards == envs.Rewards()
    assert agents.config_hash(paper) == agents.config_hash(
        agents.build("dqn", None, {**SMALL, "env.map": small_map, "env.reward": "paper"})
    )
    assert agents.config_hash(cfg) != agents.config_hash(
        agents.build("dqn", None, {**SMALL, "env.map": small_map, "agent.gamma": 0.8})
    )
