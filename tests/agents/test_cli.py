"""perdpp train / eval / config: output shapes and every user-error path (one line, exit 2)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from perdpp.bench.cli import main

FAST = ["--set", "env.max_episode_steps=20", "--set", "train.epoch_steps=40", "--set", "agent.learning_starts=40"]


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
        (["train", "--agent", "dqnn"], "unknown agent 'dqnn'"),
        (["train", "--agent", "dqn", "--sampler", "magic"], "sampler.name"),
        (["train", "--agent", "dqn", "--set", "agent.lrr=1"], "agent.lrr"),
        (["train", "--agent", "dqn", "--set", "agent.lr=fast"], "agent.lr: bad value"),
        (["train", "--agent", "dqn", "--set", "agent.lr"], "KEY=VALUE"),
        (["train", "--agent", "dqn", "--seeds", "5-3"], "--seeds"),
        (["train", "--agent", "dqn", "--epochs", "0"], "--epochs"),
        (["train", "--agent", "dqn", "--epochs", "x"], "invalid int"),
        (["train", "--agent", "dqn", "--map", "nomap"], "--map"),
        (["train", "--agent", "dqn", "--map", "/no/such/file.txt"], "--map"),
        (["train"], "--agent"),
        (["train", "--agent", "dqn", "--bogus"], "unrecognized"),
        (["eval", "/no/such/dir"], "not a saved run"),
        (["eval", "/tmp", "--episodes", "0"], "--episodes"),
        (["config"], "--list"),
        (["config", "--agent", "pded", "--set", "elastic.rule=zig"], "elastic.rule"),
    ],
)
def test_user_errors_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str], match: str) -> None:
    assert match in _err(capsys, argv)


def test_config_list_every_key(capsys: pytest.CaptureFixture[str]) -> None:
    from perdpp.agents.config import KEYS

    assert main(["config", "--list"]) == 0
    out = capsys.readouterr().out
    for k in KEYS:
        assert k.key in out
    assert main(["config", "--agent", "pded", "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["agent"] == "pded" and shown["config"]["sampler.name"] == "per_dpp"


def test_train_json_save_eval_png(capsys: pytest.CaptureFixture[str], tmp_path: Path, small_map: str) -> None:
    save = tmp_path / "run"
    argv = [
        "train",
        "--agent",
        "dqn",
        "--map",
        small_map,
        "--seeds",
        "0,2",
        "--epochs",
        "2",
        "--json",
        "--quiet",
        "--save",
        str(save),
        *FAST,
    ]
    assert main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    rows = [json.loads(line) for line in lines]
    assert [r["seed"] for r in rows] == [0, 2]
    for key in (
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
        "curve",
    ):
        assert key in rows[0]
    assert len(rows[0]["curve"]) == 2 and rows[0]["env_steps"] == 80
    png = tmp_path / "paths.png"
    assert main(["eval", str(save), "--episodes", "3", "--random-starts", "--png", str(png), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [s["seed"] for s in report["seeds"]] == [0, 2] and report["episodes"] == 3
    assert png.stat().st_size > 1000
    assert main(["eval", str(save), "--map", "map2"]) == 0
    assert "map2" in capsys.readouterr().out


def test_train_groups_give_same_results(capsys: pytest.CaptureFixture[str], small_map: str) -> None:
    base = [
        "train",
        "--agent",
        "dqn",
        "--map",
        small_map,
        "--seeds",
        "0-2",
        "--epochs",
        "1",
        "--json",
        "--quiet",
        *FAST,
    ]
    assert main(base) == 0
    one = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert main([*base, "--group-size", "1"]) == 0
    split = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [r["curve"][0]["mean_return"] for r in one] == [r["curve"][0]["mean_return"] for r in split]


def test_a_diverging_training_stops_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    from perdpp.bench.cli import main

    code = main(
        [
            "train",
            "--agent",
            "dqn",
            "--map",
            "map1",
            "--seeds",
            "0",
            "--quiet",
            "--set",
            "agent.lr=1e30",
            "--set",
            "train.epochs=2",
            "--set",
            "agent.learning_starts=100",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert err.startswith("perdpp: training diverged: seed 0's TD loss is nan at update 1 (agent.lr 1e+30")


def test_priorities_that_stop_learning_stop_training_in_one_line(capsys) -> None:  # noqa: ANN001
    # alpha 50: the sampled transitions' IS weights fall to ~1e-19, and an update soon moves no parameter.
    code = main(
        ["train", "--agent", "dqn", "--sampler", "per", "--map", "map1", "--seeds", "0", "--quiet"]
        + ["--set", "sampler.alpha=50", "--set", "train.epochs=2", "--set", "train.epoch_steps=600"]
        + ["--set", "agent.learning_starts=100"]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith("perdpp: training degenerate: seed 0's update ") and "changed no parameter" in err
    assert "a smaller sampler.alpha" in err


def test_small_weights_that_still_move_the_network_are_not_degenerate(capsys) -> None:  # noqa: ANN001
    code = main(
        ["train", "--agent", "dqn", "--sampler", "per", "--map", "map1", "--seeds", "0", "--quiet"]
        + ["--set", "sampler.alpha=1", "--set", "train.epochs=2", "--set", "train.epoch_steps=600"]
        + ["--set", "agent.learning_starts=100"]
    )
    assert code == 0, capsys.readouterr().err
