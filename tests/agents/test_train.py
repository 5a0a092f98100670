"""Training end to end: agents learn a small maze, determinism, lockstep independence, elastic activity."""

from __future__ import annotations

import json

import numpy as np
import pytest

from perdpp import agents
from perdpp.agents.loop import train_group

# A small budget on the 6x6 maze: 8 epochs of 300 steps, episodes of at most 30 steps.
SMALL = {
    "env.max_episode_steps": 30,
    "train.epochs": 8,
    "train.epoch_steps": 300,
    "agent.learning_starts": 300,
    "agent.eps_decay_steps": 1200,
    "agent.target_period": 100,
}


def _cfg(agent: str, small_map: str, sampler: str | None = None, **extra: object) -> agents.ExperimentConfig:
    return agents.build(agent, sampler, {**SMALL, "env.map": small_map, **extra})


def _assert_learns(results: list[agents.RunResult], strict: bool = True) -> None:
    """Every seed's greedy policy reaches the goal: after the last epoch (strict), or in at least
    3 of the last 4 end-of-epoch rollouts (a greedy policy near a tie between actions can flicker)."""
    for r in results:
        late = [c["greedy_success"] for c in r.curve[-4:]]
        ok = r.greedy_success if strict else sum(late) >= 3
        assert ok, f"seed {r.seed}: greedy rollouts {late}, last path {r.final_path}"
        assert r.best_path_length is not None and r.best_path_length >= r.optimal_length
        if r.greedy_success:
            assert r.path_length is not None and r.best_path_length <= r.path_length


def test_dqn_learns_small_maze(small_map: str) -> None:
    results = agents.train(_cfg("dqn", small_map), [0, 1, 2])
    _assert_learns(results)
    r = results[0]
    assert r.optimal_length == 7 and len(r.curve) == 8 and r.env_steps == 2400
    assert r.d_hist == [2400]  # one-step transitions only
    assert r.curve[-1]["success_rate"] > r.curve[0]["success_rate"]
    json.dumps(r.to_dict())


def test_nstep_learns_small_maze(small_map: str) -> None:
    results = agents.train(_cfg("nstep", small_map), [0, 1, 2])
    _assert_learns(results)
    hist = results[0].d_hist
    assert len(hist) == 3 and hist[2] > hist[0]  # mostly full 3-step windows, shorter ones at episode ends


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["elastic", "pded"])
def test_elastic_agents_learn_small_maze(small_map: str, agent: str) -> None:
    results = agents.train(_cfg(agent, small_map, **{"train.epochs": 12}), [0, 1, 2])
    _assert_learns(results, strict=False)


@pytest.mark.parametrize("agent", ["elastic", "pded"])
def test_elastic_agents_fast_path_one_seed(small_map: str, agent: str) -> None:
    _assert_learns(agents.train(_cfg(agent, small_map, **{"train.epochs": 10}), [0]), strict=False)


def test_same_seed_identical_curves(small_map: str) -> None:
    cfg = _cfg("pded", small_map, **{"train.epochs": 2})
    a, b = agents.train(cfg, [4]), agents.train(cfg, [4])
    strip = ("wall_s", "clustering_s")
    for x, y in zip(a[0].curve, b[0].curve):
        assert {k: v for k, v in x.items() if k not in strip} == {k: v for k, v in y.items() if k not in strip}
    assert a[0].d_hist == b[0].d_hist and a[0].final_path == b[0].final_path


@pytest.mark.parametrize("agent", ["dqn", "pded"])
def test_lockstep_seed_matches_alone(small_map: str, agent: str) -> None:
    """Seed 2 trained in a group of 4 equals seed 2 trained alone: bit-identical (tolerance 0).

    Covers the first 600 env steps (300 updates): network init, exploration draws,
    sampler draws, HDBSCAN labels and every update are per seed.
    """
    cfg = _cfg(agent, small_map, **{"train.epochs": 2})
    group = train_group(cfg, [0, 1, 2, 3])
    alone = train_group(cfg, [2])
    strip = ("wall_s", "clustering_s")
    for x, y in zip(group.results[2].curve, alone.results[0].curve):
        assert {k: v for k, v in x.items() if k not in strip} == {k: v for k, v in y.items() if k not in strip}
    for pg, pa in zip(group.networks.params, alone.networks.params):
        assert np.array_equal(pg[2].numpy(), pa[0].numpy())


def test_elastic_active_on_map1_with_defaults() -> None:
    """Default elastic on Map 1 stores segments longer than one step, and logs their distribution."""
    cfg = agents.build("elastic", overrides={"train.epochs": 2})
    r = agents.train(cfg, [0])[0]
    assert sum(r.d_hist[1:]) > 0, r.d_hist
    assert len(r.d_hist) == cfg.elastic.max_d
    assert all(c["mean_steps"] > 1.0 for c in r.curve)
    assert r.timing["clustering_s"] > 0 and all("clustering_s" in c for c in r.curve)
    assert sum(c["stored"] for c in r.curve) == sum(r.d_hist)


def test_result_fields_and_protocol(small_map: str) -> None:
    r = agents.train(_cfg("dqn", small_map, **{"train.epochs": 3, "train.final_window": 2}), [0])[0]
    d = r.to_dict()
    for key in (
        "agent",
        "sampler",
        "map",
        "map_digest",
        "seed",
        "config",
        "final_success",
        "convergence_epoch",
        "greedy_success",
        "path_length",
        "turns",
        "best_path_length",
        "best_turns",
        "optimal_length",
        "optimal_turns",
        "env_steps",
        "wall_s",
        "steps_per_s",
        "final_path",
        "best_path",
        "timing",
        "d_hist",
        "curve",
    ):
        assert key in d
    rates = [c["success_rate"] for c in r.curve]
    assert r.final_success == pytest.approx(np.mean(rates[-2:]))
    assert rates[r.convergence_epoch - 1] >= r.final_success - 1e-9
    assert all(rates[i] < r.final_success - 1e-9 for i in range(r.convergence_epoch - 1))
    assert set(r.timing) == {"env_s", "learner_s", "sampler_s", "clustering_s", "other_s"}
    assert all(c["episodes"] >= 1 for c in r.curve)
    assert r.final_path[0] == [0, 0]  # the small map's start
    assert agents.RunResult.from_dict(json.loads(json.dumps(d))) == r
