"""Parameter-shared multi-agent training: agents learn, metrics, determinism, stream collectors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from perdpp import agents, envs
from perdpp.agents.collect import Elastic, NStep, OneStep
from perdpp.agents.config import ElasticConfig
from perdpp.envs.multi import load_multi_map

# A small budget on multi_pair (6x6, two agents whose straight paths meet): 4000 joint env steps.
QUICK = {
    "env.kind": "multi",
    "env.map": "multi_pair",
    "train.epochs": 8,
    "train.epoch_steps": 500,
    "env.max_episode_steps": 30,
    "agent.learning_starts": 200,
    "agent.eps_decay_steps": 3000,
    "agent.target_period": 100,
}


def _cfg(agent: str, **extra: object) -> agents.ExperimentConfig:
    return agents.config.build(agent, overrides={**QUICK, **extra})


def train_multi(cfg: agents.ExperimentConfig, seeds: list[int]) -> list[dict]:
    return [r.to_dict() for r in agents.train(cfg, seeds)]


def _learned(r: dict) -> None:
    assert r["greedy_joint_success"], r["curve"][-1]
    assert r["greedy_agent_success"] == [True, True]
    assert r["greedy_conflicts"] == 0
    assert r["sum_path_length"] >= r["sum_optimal_length"] == 9
    assert r["curve"][-1]["success_rate"] > 0.8  # joint success


def test_two_agents_learn_to_reach_their_goals_without_colliding() -> None:
    results = train_multi(_cfg("dqn"), seeds=[0, 1])
    for r in results:
        _learned(r)
        assert r["k"] == 2 and r["map"] == "multi_pair" and r["placement_seed"] is None
        assert r["optimal_lengths"] == [5, 4]
        assert len(r["final_paths"]) == 2 and r["final_paths"][0][0] == [2, 0]
        assert r["agent_steps"] <= 2 * r["env_steps"]
    json.dumps(results)


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["nstep", "elastic", "pded"])
def test_every_step_mechanism_learns(agent: str) -> None:
    results = train_multi(_cfg(agent, **{"train.epochs": 10}), seeds=[0])
    _learned(results[0])
    if agent != "nstep":
        assert sum(results[0]["d_hist"][1:]) > 0  # elastic segments longer than one step were stored


@pytest.mark.parametrize(
    "agent,sampler,extra",
    [
        ("dqn", "per", {}),
        ("dqn", "dpp", {}),
        ("elastic", "uniform", {}),
        ("nstep", "per_dpp", {}),
        ("elastic", "per", {"elastic.features": "hidden", "elastic.rule": "section"}),
    ],
)
def test_any_sampler_and_mechanism_runs(agent: str, sampler: str, extra: dict) -> None:
    cfg = agents.config.build(
        agent,
        sampler,
        {
            **QUICK,
            "train.epochs": 2,
            "train.epoch_steps": 100,
            "agent.learning_starts": 50,
            "elastic.bank_size": 32,
            **extra,
        },
    )
    r = train_multi(cfg, seeds=[3])[0]
    assert r["sampler"] == sampler and len(r["curve"]) == 2 and r["updates"] > 0
    assert sum(r["d_hist"]) == sum(e["stored"] for e in r["curve"]) > 0


def test_same_seed_same_run_and_group_independence() -> None:
    cfg = _cfg("dqn", **{"train.epochs": 2, "train.epoch_steps": 150, "agent.learning_starts": 100})
    alone = train_multi(cfg, seeds=[5])[0]
    again = train_multi(cfg, seeds=[5])[0]
    grouped = train_multi(cfg, seeds=[4, 5])[1]
    timing = ("wall_s", "clustering_s")

    def curve(r: dict) -> list[dict]:
        return [{k: v for k, v in e.items() if k not in timing} for e in r["curve"]]

    assert curve(alone) == curve(again)
    # Seed 5 in a group of two: same episodes and greedy rollouts; the loss only up to the
    # float rounding a batched matrix product may add (bit-identical on the machines tried).
    for x, y in zip(curve(alone), curve(grouped)):
        assert x.pop("loss") == pytest.approx(y.pop("loss"), rel=1e-5)
        assert x == y


def test_placed_agents_on_a_single_agent_map() -> None:
    cfg = agents.config.build(
        "dqn",
        overrides={
            **QUICK,
            "env.map": "map2",
            "train.epochs": 1,
            "train.epoch_steps": 100,
            "env.max_episode_steps": 50,
            "env.agents": 4,
            "env.placement_seed": 3,
        },
    )
    r = train_multi(cfg, seeds=[0])[0]
    maze = load_multi_map("map2", 4, 3)
    assert r["k"] == 4 and r["placement_seed"] == 3 and r["map"] == "map2+k4@3"
    assert r["optimal_lengths"] == [envs.solve(maze.agent_maze(i)).length for i in range(4)]


def test_bad_agent_count_and_seeds() -> None:
    with pytest.raises(ValueError, match="3 agents do not fit"):
        train_multi(_cfg("dqn", **{"env.agents": 3}), seeds=[0])
    with pytest.raises(ValueError, match="env.agents"):
        _cfg("dqn", **{"env.agents": -1})
    with pytest.raises(ValueError, match="distinct"):
        train_multi(_cfg("dqn"), seeds=[1, 1])


def test_multi_keys_need_multi_kind_and_leave_single_agent_hashes_alone() -> None:
    with pytest.raises(ValueError, match="env.agents: only meaningful with env.kind=multi"):
        agents.config.build("dqn", overrides={"env.agents": 2})
    with pytest.raises(ValueError, match="env.placement_seed"):
        agents.config.build("dqn", overrides={"env.placement_seed": 2})
    # A single-agent config hashes as it did before the multi keys, env.reward and sampler.weights existed
    # (stores keep their cells).
    single = agents.config.build("dqn")
    assert agents.config_hash(single) == agents.config_hash(single.replace({"env.kind": "single"}))
    import hashlib

    # Every key added since (multi, env.reward, sampler.weights, the protocol keys...) is left out at its default.
    flat = {k: v for k, v in single.flat().items() if k in agents.config._HASHED_ALWAYS}
    blob = json.dumps(flat, sort_keys=True, separators=(",", ":"))
    assert agents.config_hash(single) == hashlib.sha256(blob.encode()).hexdigest()
    multi = [_cfg("dqn"), _cfg("dqn", **{"env.agents": 2}), _cfg("dqn", **{"env.placement_seed": 1})]
    assert len({agents.config_hash(c) for c in [single, *multi]}) == 4


def _step_args(m: int, active: np.ndarray, term: np.ndarray | None = None) -> tuple:
    obs = np.arange(m * 3, dtype=np.float32).reshape(m, 3)
    feat = torch.zeros(m, 8)
    return (
        active,
        obs,
        np.arange(m) % 8,
        np.ones(m),
        obs + 1,
        np.zeros(m, bool) if term is None else term,
        np.zeros(m, bool),
        feat,
        feat,
    )


def test_one_step_collector_drops_agents_that_are_done() -> None:
    rows = OneStep(4).step(*_step_args(4, np.array([True, False, True, False])))
    assert rows.groups.tolist() == [0, 2] and rows.steps.tolist() == [1, 1]
    assert OneStep(2).step(*_step_args(2, np.array([False, False]))) is None


def test_nstep_collector_flushes_at_an_agent_end_and_forgets_idle_streams() -> None:
    col = NStep(2, n=3, gamma=0.5)
    both = np.array([True, True])
    assert col.step(*_step_args(2, both)) is None
    rows = col.step(*_step_args(2, both, term=np.array([True, False])))  # agent 0 is done after 2 steps
    assert rows.groups.tolist() == [0, 0] and rows.steps.tolist() == [2, 1]
    assert rows.rewards.tolist() == [1.5, 1.0] and rows.terminated.all()
    rows = col.step(*_step_args(2, np.array([False, True])))  # stream 0 sits out: no rows, no state
    assert rows.groups.tolist() == [1] and rows.steps.tolist() == [3]
    assert len(col.windows[0]) == 0


def test_elastic_collector_shares_a_bank_per_seed_and_masks_idle_streams() -> None:
    cfg = ElasticConfig(bank_size=16, min_cluster_size=2, refit_every=2, max_d=4)
    col = Elastic(num_seeds=2, k=2, obs_dim=3, feat_dim=8, gamma=0.9, cfg=cfg)
    active = np.array([True, False, True, True])
    for _ in range(3):
        rows = col.step(*_step_args(4, active))
        if rows is not None:
            assert 1 not in rows.groups.tolist()
    assert col.banks[0].count == 3 and col.banks[1].count == 6  # seed 0 has one agent on the grid, seed 1 two
    assert col.segmenter.k[1] == 0 and col.segmenter.ret[1] == 0.0


def test_results_carry_each_value_once_under_the_joint_names() -> None:
    r = train_multi(_cfg("dqn", **{"train.epochs": 1, "train.epoch_steps": 100}), [0])[0]
    assert not {"final_success", "greedy_success", "path_length", "best_path_length", "optimal_length"} & set(r)
    assert r["sum_optimal_length"] == 9 and r["k"] == 2
    epoch = r["curve"][0]
    assert "success_rate" in epoch and not {"joint_success_rate", "greedy_joint_success", "greedy_sum_length"} & set(
        epoch
    )
    assert agents.multi.MultiRunResult.from_dict({**r, "final_success": 0.5}).to_dict() == r  # older runs' aliases
