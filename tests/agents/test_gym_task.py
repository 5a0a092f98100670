"""Gymnasium tasks (``env.kind = gym``): config, ``--env`` errors, lockstep seeds, every agent and sampler, learning."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from perdpp import agents, samplers
from perdpp.agents.config import build, config_hash, from_flat
from perdpp.agents.gym_result import GymRunResult
from perdpp.bench.cli import main

#: A few env steps on CartPole-v1 with small nets and buffers: seconds per run.
TINY = {
    "env.kind": "gym",
    "env.map": "CartPole-v1",
    "train.epochs": 2,
    "train.epoch_steps": 150,
    "agent.learning_starts": 40,
    "agent.batch_size": 16,
    "agent.hidden": "16",
    "sampler.capacity": 400,
    "elastic.bank_size": 16,
    "elastic.min_cluster_size": 2,
    "elastic.refit_every": 5,
}

#: What the maze configs hashed to before Gymnasium tasks existed: a new kind must not move them.
MAZE_HASHES = [
    ("dqn", {}, "fee2301d0c417b77414719d52c911d7314f634841c6213efc9e799fb0548eea3"),
    ("pded", {"env.map": "map2"}, "22823a7d48e6fcb7700001bd17ad25d93b87ef8c9090306f0da8476a77bc9bf1"),
    (
        "nstep",
        {"env.kind": "multi", "env.map": "multi_cross"},
        "dcba24e8d0eea7647a77ce04026c7d057000a263962d719a4fb6caf96e7e8dcf",
    ),
    (
        "elastic",
        {"agent.lr": 5e-4, "train.epochs": 20},
        "818865ba94f3053a073d979ebd0c89a767dc4295d6f60467e60ae287683cfc03",
    ),
]

#: Fields of the per-epoch curve every Gymnasium run has, and those that are None there (no success).
CURVE_FIELDS = {"mean_return", "episodes", "greedy_return", "greedy_length", "loss", "epsilon", "stored"}
NO_SUCCESS = {"success_rate", "greedy_success", "greedy_turns", "greedy_cycle", "start_cells"}
TIMING = {"wall_s", "steps_per_s", "timing", "clustering_s"}


def _timeless(x: object) -> object:
    if isinstance(x, dict):
        return {k: _timeless(v) for k, v in x.items() if k not in TIMING and k != "group_seeds"}
    if isinstance(x, list):
        return [_timeless(v) for v in x]
    return x


@pytest.mark.parametrize("agent,overrides,digest", MAZE_HASHES)
def test_maze_config_hashes_stay_as_they_were(agent: str, overrides: dict, digest: str) -> None:
    assert config_hash(build(agent, overrides=overrides)) == digest


def test_gym_config_round_trips_and_hashes_apart() -> None:
    cfg = build("dqn", overrides={"env.kind": "gym", "env.map": "CartPole-v1"})
    again = from_flat(json.loads(json.dumps(cfg.flat())))
    assert again == cfg and config_hash(again) == config_hash(cfg)
    other = build("dqn", overrides={"env.kind": "gym", "env.map": "Acrobot-v1"})
    assert len({config_hash(cfg), config_hash(other), config_hash(build("dqn"))}) == 3


@pytest.mark.parametrize(
    "key,value",
    [
        ("env.max_episode_steps", 50),
        ("env.random_start", True),
        ("env.reward", "potential"),
        ("env.agents", 2),
        ("env.placement_seed", 1),
    ],
)
def test_maze_keys_are_refused_for_gym_tasks(key: str, value: object) -> None:
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        build("dqn", overrides={"env.kind": "gym", "env.map": "CartPole-v1", key: value})


def _err(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("perdpp")
    return lines[0]


@pytest.mark.parametrize(
    "argv,match",
    [
        (["--env", "CartPol-v1"], "unknown Gymnasium id 'CartPol-v1'"),
        (["--env", "CartPole-v9"], "unknown Gymnasium id 'CartPole-v9'"),
        (["--env", "MountainCarContinuous-v0"], "action space Box(shape (1,), float32) is not supported (valid: "),
        (["--env", "FrozenLake-v1"], "observation space Discrete(16) is not supported (valid: a Discrete action space"),
        (["--env", "Taxi-v3"], "Gymnasium id 'Taxi-v3': Environment version v3 for `Taxi` is deprecated"),
        (["--env", "gym"], "--env gym needs --map"),
        (["--env", "CartPole-v1", "--map", "map1"], "--map: not with --env CartPole-v1"),
        (["--env", "CartPole-v1", "--num-agents", "2"], "--num-agents needs --env multi"),
        (["--env", "CartPole-v1", "--set", "env.max_episode_steps=50"], "env.max_episode_steps"),
        (["--map", "CartPole-v1"], "(a Gymnasium id: give --env CartPole-v1)"),
    ],
)
def test_env_errors_are_one_line(capsys: pytest.CaptureFixture[str], argv: list[str], match: str) -> None:
    assert match in _err(capsys, ["train", "--agent", "dqn", *argv, "--quiet"])


def test_train_cli_runs_cartpole(capsys: pytest.CaptureFixture[str]) -> None:
    sets = [x for k, v in TINY.items() if k not in ("env.kind", "env.map") for x in ("--set", f"{k}={v}")]
    assert main(["train", "--agent", "dqn", "--env", "CartPole-v1", "--seeds", "0,1", *sets, "--quiet", "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2
    for line in lines:
        d = json.loads(line)
        r = GymRunResult.from_dict(d)
        assert r.to_dict() == d
        assert r.map == "CartPole-v1" and r.max_episode_steps == 500 and (r.obs_dim, r.n_actions) == (4, 2)
        assert "final_success" not in d and "greedy_success" not in d
        assert r.final_return is not None and math.isfinite(r.final_return) and r.final_return > 0
        assert r.episodes > 0 and r.final_episodes > 0
        assert len(r.curve) == 2 and r.env_steps == 300
        for e in r.curve:
            assert CURVE_FIELDS <= set(e) and all(e[k] is None for k in NO_SUCCESS)
            assert 1 <= e["greedy_length"] <= 500 and e["greedy_return"] == e["greedy_length"]  # +1 per step
        assert r.best_greedy_return == max(e["greedy_return"] for e in r.curve)


@pytest.mark.parametrize("agent", ["dqn", "nstep", "elastic"])
def test_a_seed_alone_is_the_seed_in_a_group(agent: str) -> None:
    cfg = build(agent, overrides=TINY)
    alone = agents.train_group(cfg, [3])
    group = agents.train_group(cfg, [1, 3, 5])
    assert _timeless(alone.results[0].to_dict()) == _timeless(group.results[1].to_dict())
    for a, b in zip(alone.networks.of_seed(3), group.networks.of_seed(3)):
        assert torch.equal(a, b)
    assert _timeless(group.results[0].to_dict()) != _timeless(group.results[1].to_dict())


def test_truncation_bootstraps_and_termination_does_not() -> None:
    """A time-limit end is stored not terminated; a pole falling is stored terminated."""
    from perdpp.agents.gym_task import GymTaskEnv

    task = GymTaskEnv(build("dqn", overrides={"env.kind": "gym", "env.map": "CartPole-v1"}), 1)
    task.reset([0])
    fell = None
    for _ in range(500):
        st = task.step(np.zeros((1, 1), np.int64))  # always push left: the pole falls within ~10 steps
        if st.ended[0]:
            fell = st
            break
    assert fell is not None and fell.terminated[0, 0] and not fell.truncated[0, 0]
    assert not np.array_equal(fell.state, fell.real_next)  # the next episode's start, the final obs apart
    task.envs[0].unwrapped.steps_beyond_terminated = None
    limit = task.envs[0]
    limit._elapsed_steps = 499  # gymnasium's TimeLimit: the next step is its 500th
    task.envs[0].unwrapped.state = np.zeros(4)
    st = task.step(np.zeros((1, 1), np.int64))
    assert st.truncated[0, 0] and not st.terminated[0, 0] and st.ended[0]


@pytest.mark.parametrize("sampler", samplers.available())
def test_every_sampler_trains_on_cartpole(sampler: str) -> None:
    cfg = build("dqn", sampler, {**TINY, "train.epochs": 1})
    (r,) = agents.train(cfg, [0])
    assert r.final_return is not None and math.isfinite(r.final_return) and r.updates > 0


@pytest.mark.parametrize("agent", ["nstep", "elastic", "pded"])
def test_every_agent_trains_on_cartpole(agent: str) -> None:
    (r,) = agents.train(build(agent, overrides={**TINY, "train.epochs": 1}), [0])
    assert r.final_return is not None and math.isfinite(r.final_return) and sum(r.d_hist) > 0
    if agent in ("elastic", "pded"):  # HDBSCAN clustered the 2-long Q-vectors and segments got longer than 1
        assert r.curve[-1]["clusters"] is not None and len(r.d_hist) == 4 and sum(r.d_hist[1:]) > 0


#: Double DQN on CartPole-v1 that learns: CartPole's usual discount, unscaled rewards, 2000-step epochs.
LEARN = {
    "env.kind": "gym",
    "env.map": "CartPole-v1",
    "agent.gamma": 0.99,
    "agent.reward_scale": 1.0,
    "agent.lr": 5e-4,
    "agent.double": True,
    "agent.batch_size": 64,
    "agent.learning_starts": 1000,
    "agent.eps_decay_steps": 10000,
    "agent.eps_end": 0.01,
    "agent.target_period": 1000,
    "train.epoch_steps": 2000,
}


def test_dqn_return_rises_on_cartpole() -> None:
    """The fast path of the learning test: 12k steps take the return from the random policy's ~22 past 100."""
    cfg = build("dqn", overrides={**LEARN, "train.epochs": 6, "train.final_window": 2})
    (r,) = agents.train(cfg, [0])
    assert r.curve[0]["mean_return"] < 40 and r.final_return > 100, [e["mean_return"] for e in r.curve]


@pytest.mark.slow
def test_dqn_learns_cartpole() -> None:
    """60k env steps per seed: the mean over seeds 0-2 of the return of the last 3 epochs' episodes is >= 150.

    (Measured: 225.2, 135.7, 171.3; runs are bit-exact, so this is the number every machine gets.)
    """
    cfg = build("dqn", overrides={**LEARN, "train.epochs": 30, "train.final_window": 3})
    results = agents.train(cfg, [0, 1, 2])
    finals = [r.final_return for r in results]
    assert float(np.mean(finals)) >= 150, finals
