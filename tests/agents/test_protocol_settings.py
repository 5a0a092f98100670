"""The protocol keys published DQN setups need: gradient steps per training step, a target period in env
steps, greedy evaluation episodes after training, and the last-100-episode return."""

from __future__ import annotations

import numpy as np
import pytest

from perdpp.agents import learner as learner_mod
from perdpp.agents.collect import first_update_step
from perdpp.agents.config import build, config_hash
from perdpp.agents.loop import train_group

GYM = {
    "env.kind": "gym",
    "env.map": "CartPole-v1",
    "train.epochs": 2,
    "train.epoch_steps": 150,
    "agent.learning_starts": 40,
    "agent.batch_size": 16,
    "agent.hidden": "16",
    "sampler.capacity": 400,
    "agent.reward_scale": 1.0,
}


def _run(overrides: dict, seeds: list[int] | None = None):
    cfg = build("dqn", "uniform", {**GYM, **overrides})
    return cfg, train_group(cfg, seeds or [0]).results


def test_new_keys_at_their_defaults_leave_the_hash_alone() -> None:
    base = build("dqn", "uniform", {})
    same = build(
        "dqn", "uniform", {"agent.gradient_steps": 1, "agent.target_unit": "updates", "train.eval_episodes": 0}
    )
    assert config_hash(base) == config_hash(same)
    assert config_hash(build("dqn", "uniform", {"agent.gradient_steps": 2})) != config_hash(base)


@pytest.mark.parametrize("steps,freq", [(1, 1), (3, 1), (4, 5)])
def test_gradient_steps_updates_per_training_step(steps: int, freq: int) -> None:
    cfg, (r,) = _run({"agent.gradient_steps": steps, "agent.train_freq": freq})
    first = first_update_step(cfg, 1)
    training_steps = sum(1 for t in range(first, 300) if t % freq == 0)
    assert r.updates == steps * training_steps


def _copies(monkeypatch: pytest.MonkeyPatch, overrides: dict) -> tuple[object, list[int]]:
    """The learner's update count at each target copy of a run."""
    seen: list[int] = []
    real = learner_mod.Learner.sync_target

    def spy(self: learner_mod.Learner) -> None:
        seen.append(self.updates)
        real(self)

    monkeypatch.setattr(learner_mod.Learner, "sync_target", spy)
    cfg, _ = _run(overrides)
    return cfg, seen


def test_target_period_in_env_steps(monkeypatch: pytest.MonkeyPatch) -> None:
    period, freq = 25, 3
    cfg, seen = _copies(
        monkeypatch, {"agent.target_unit": "env_steps", "agent.target_period": period, "agent.train_freq": freq}
    )
    first = first_update_step(cfg, 1)
    want = [sum(1 for u in range(first, t + 1) if u % freq == 0) for t in range(first, 300) if t % period == 0]
    assert seen == want


def test_target_period_in_updates(monkeypatch: pytest.MonkeyPatch) -> None:
    _, seen = _copies(monkeypatch, {"agent.target_period": 50})
    assert seen and all(u % 50 == 0 for u in seen)
    assert seen == list(range(50, seen[-1] + 1, 50))


def test_eval_episodes_and_last_100_return() -> None:
    _, (r,) = _run({"train.eval_episodes": 4})
    assert r.eval_episodes == 4 and np.isfinite(r.eval_return) and r.eval_return_std >= 0
    # Fewer than 100 training episodes ended: last100_return is the mean of them all.
    episodes = sum(e["episodes"] for e in r.curve)
    assert 0 < episodes < 100
    total = sum(e["mean_return"] * e["episodes"] for e in r.curve if e["episodes"])
    assert r.last100_return == pytest.approx(total / episodes)


def test_evaluation_of_a_seed_is_the_same_in_a_group() -> None:
    _, (alone,) = _run({"train.eval_episodes": 3}, [1])
    _, group = _run({"train.eval_episodes": 3}, [0, 1])
    assert group[1].eval_return == alone.eval_return
    assert group[1].last100_return == alone.last100_return


def test_without_eval_episodes_there_is_no_eval_return() -> None:
    _, (r,) = _run({})
    assert r.eval_return is None and r.eval_episodes == 0


def test_eval_episodes_refused_on_mazes() -> None:
    with pytest.raises(ValueError, match="train.eval_episodes: only with env.kind=gym"):
        build("dqn", "uniform", {"train.eval_episodes": 5})


@pytest.mark.parametrize(
    "key,value,match",
    [
        ("agent.gradient_steps", 0, "agent.gradient_steps"),
        ("agent.target_unit", "epochs", "valid: updates, env_steps"),
        ("train.eval_episodes", -1, "train.eval_episodes"),
    ],
)
def test_bad_values_name_the_key(key: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        build("dqn", "uniform", {**GYM, key: value})
