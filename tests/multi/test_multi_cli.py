"""``perdpp train --env multi``: parameter-shared training from the command line."""

from __future__ import annotations

import json

import pytest

from perdpp.bench.cli import main

FAST = ["--set", "train.epoch_steps=200", "--set", "agent.learning_starts=100", "--set", "env.max_episode_steps=50"]


def test_train_multi_prints_one_json_object_per_seed(capsys) -> None:
    code = main(
        [
            "train",
            "--env",
            "multi",
            "--agent",
            "dqn",
            "--map",
            "multi_pair",
            "--seeds",
            "0,1",
            "--epochs",
            "1",
            "--json",
            "--quiet",
            *FAST,
        ]
    )
    assert code == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["seed"] for r in rows] == [0, 1]
    for r in rows:
        assert r["k"] == 2 and r["sum_optimal_length"] > 0
        assert len(r["curve"]) == 1 and 0.0 <= r["final_joint_success"] <= 1.0


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--env", "multi", "--map", "multi_pair", "--num-agents", "9"], "at most 2"),
        (["--env", "multi", "--map", "multi_pair", "--num-agents", "0"], "--num-agents"),
        (["--env", "multi", "--map", "no_such_map"], "--map"),
        (["--env", "multi", "--map", "multi_pair", "--save", "x"], "--save is not available"),
        (["--num-agents", "2"], "--num-agents needs --env multi"),
        (["--env", "multi", "--map", "multi_pair", "--set", "sampler.alpha=-1"], "sampler.alpha"),
    ],
)
def test_train_multi_mistakes_exit_2_with_one_line(capsys, argv: list[str], needle: str) -> None:
    code = main(["train", "--agent", "dqn", "--quiet", *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
