"""agent.network = minatar: the MinAtar paper's convolutional Q-network inside the learner and the loop."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from perdpp.agents.config import AgentConfig, build
from perdpp.agents.learner import Learner
from perdpp.agents.loop import train_group

pytest.importorskip("minatar", reason="the optional minatar extra is not installed")

TINY = {
    "env.kind": "gym",
    "env.map": "MinAtar/Breakout-v0",
    "agent.network": "minatar",
    "agent.hidden": "128",
    "train.epochs": 2,
    "train.epoch_steps": 120,
    "agent.learning_starts": 40,
    "agent.batch_size": 16,
    "sampler.capacity": 300,
    "agent.reward_scale": 1.0,
    "agent.optimizer": "rmsprop",
    "agent.rmsprop_centered": True,
}


def _timeless(curve: list[dict]) -> list[dict]:
    return [{k: v for k, v in e.items() if k not in ("wall_s", "clustering_s")} for e in curve]


@pytest.mark.parametrize("sampler", ["uniform", "per_dpp"])
def test_the_conv_network_trains_and_a_seed_is_itself_in_a_group(sampler: str) -> None:
    cfg = build("dqn", sampler, TINY)
    alone = train_group(cfg, [2])
    group = train_group(cfg, [0, 2])
    (a,) = alone.results
    assert a.updates > 0 and np.isfinite(a.curve[-1]["loss"])
    assert _timeless(group.results[1].curve) == _timeless(a.curve)
    for p_alone, p_group in zip(alone.networks.params, group.networks.params):
        assert np.array_equal(p_alone[0].numpy(), p_group[1].numpy())
    assert [tuple(p.shape[1:]) for p in alone.networks.params] == [
        (36, 16),
        (1, 16),
        (1024, 128),
        (1, 128),
        (128, 6),
        (1, 6),
    ]


def _image_batch(S: int, B: int, seed: int) -> SimpleNamespace:
    rng = np.random.default_rng(seed)
    return SimpleNamespace(
        obs=(rng.random((S, B, 400)) < 0.05).astype(np.float32),
        next_obs=(rng.random((S, B, 400)) < 0.05).astype(np.float32),
        actions=rng.integers(0, 6, (S, B)),
        rewards=rng.normal(size=(S, B)).astype(np.float32),
        steps=np.ones((S, B), np.int32),
        terminated=rng.random((S, B)) < 0.2,
        weights=rng.random((S, B), dtype=np.float32),
    )


def test_an_update_from_candidate_rows_equals_a_fresh_pass_with_the_conv_network() -> None:
    """per_dpp's order (TD errors of K candidates, then an update on B of them) with the conv network: the
    learner's shortcuts give the networks and TD errors of its full passes, bit for bit."""
    cfg = AgentConfig(network="minatar", hidden=(128,), optimizer="rmsprop", rmsprop_centered=True, target_period=2)
    reuse = Learner(cfg, [0, 1], 400, 6, obs_shape=(10, 10, 4))
    fresh = Learner(cfg, [0, 1], 400, 6, shortcuts=False, obs_shape=(10, 10, 4))
    rng = np.random.default_rng(4)
    for i in range(5):
        cand = _image_batch(2, 64, seed=10 + i)
        rows = np.stack([rng.choice(64, size=16, replace=False) for _ in range(2)])
        chosen = SimpleNamespace(
            **{
                k: np.ascontiguousarray(np.take_along_axis(v, rows.reshape(rows.shape + (1,) * (v.ndim - 2)), axis=1))
                for k, v in vars(cand).items()
            }
        )
        assert np.array_equal(reuse.td_errors(cand), fresh.td_errors(cand))
        assert np.array_equal(reuse.update(chosen, rows), fresh.update(chosen))
    assert np.array_equal(reuse.both.numpy(), fresh.both.numpy())


def test_the_conv_network_needs_an_image() -> None:
    with pytest.raises(ValueError, match=r"minatar needs an image observation .* got shape \(4,\)"):
        Learner(AgentConfig(network="minatar", hidden=(128,)), [0], 4, 2, obs_shape=(4,))


@pytest.mark.parametrize(
    "overrides,match",
    [
        ({"env.kind": "single", "env.map": "map1"}, "config key env.kind: agent.network=minatar"),
        ({"agent.hidden": "128,128"}, "config key agent.hidden: agent.network=minatar"),
    ],
)
def test_bad_conv_configs_are_one_line(overrides: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match) as exc:
        build("dqn", "uniform", {**TINY, **overrides})
    assert "\n" not in str(exc.value)


def test_the_cli_refuses_the_conv_network_off_images_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    from perdpp.bench.cli import main

    argv = ["train", "--agent", "dqn", "--env", "CartPole-v1", "--set", "agent.network=minatar"]
    assert main([*argv, "--set", "agent.hidden=128"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "minatar needs an image observation" in err and "shape (4,)" in err


def test_the_memory_bound_counts_the_conv_network() -> None:
    from perdpp.bench.limits import group_bytes

    _, nets = group_bytes(build("dqn", "uniform", TINY), 10)
    params = 36 * 16 + 16 + 1024 * 128 + 128 + 128 * 6 + 6
    assert nets >= 10 * 4 * params
