"""Protocols copied from published DQN setups: per-map settings in a grid, the ``[page.reference]`` table,
the rule that judges our seeds against a published value, and the presets that use them."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from perdpp.bench.cli import main
from perdpp.bench.grid import GridError, GridSpec, expand, load_preset, parse_toml
from perdpp.bench.leaderboard.page_spec import PageSpecError, from_mapping
from perdpp.bench.leaderboard.sections.reference import judge

TINY = {
    "env.kind": "gym",
    "train.epochs": 1,
    "train.epoch_steps": 120,
    "agent.learning_starts": 40,
    "agent.batch_size": 16,
    "agent.hidden": "16",
    "sampler.capacity": 300,
    "agent.reward_scale": 1.0,
}
REFERENCE = {
    "source": "a test",
    "score": "last100_return",
    "spread": "std over 3 seeds",
    "values": {"CartPole-v1": [20.0, 5.0]},
}


def test_by_map_settings_reach_only_their_map() -> None:
    spec = GridSpec(runs=["dqn:uniform"], maps=["CartPole-v1", "Acrobot-v1"], set=dict(TINY))
    spec.by_map = {"Acrobot-v1": {"agent.lr": 6.3e-4}}
    cells = {c.map: c for c in expand(spec).cells}
    assert cells["Acrobot-v1"].config["agent.lr"] == 6.3e-4
    assert cells["CartPole-v1"].config["agent.lr"] == 1e-3
    assert cells["Acrobot-v1"].variant == ""  # a protocol's own settings do not name a variant


def test_by_map_reads_from_toml_and_a_run_override_wins() -> None:
    text = """
runs = ["dqn:uniform agent.lr=0.01"]
maps = ["CartPole-v1"]
[set]
"env.kind" = "gym"
[by_map."CartPole-v1"]
"agent.lr" = 0.002
"agent.batch_size" = 16
"""
    (cell,) = expand(parse_toml(text, "t.toml")).cells
    assert cell.config["agent.lr"] == 0.01 and cell.config["agent.batch_size"] == 16


@pytest.mark.parametrize(
    "by_map,match",
    [
        ({"MountainCar-v0": {"agent.lr": 0.1}}, r"by_map\.MountainCar-v0: not one of the grid's maps"),
        ({"CartPole-v1": {"env.map": "Acrobot-v1"}}, r"by_map\.CartPole-v1: env\.map"),
        ({"CartPole-v1": {"agent.lr": -1}}, r"config key agent\.lr"),
    ],
)
def test_bad_by_map_is_one_line(by_map: dict, match: str) -> None:
    spec = GridSpec(runs=["dqn"], maps=["CartPole-v1"], set=dict(TINY))
    spec.by_map = by_map
    with pytest.raises(GridError, match=match) as exc:
        expand(spec)
    assert "\n" not in str(exc.value)


def test_reference_table_round_trips() -> None:
    spec = from_mapping({"sections": ["reference"], "reference": REFERENCE}, "t")
    assert spec.reference is not None and spec.reference.values == {"CartPole-v1": (20.0, 5.0)}
    assert spec.reference.run == "dqn+uniform"
    assert from_mapping(spec.to_dict(), "t") == spec


@pytest.mark.parametrize(
    "page,match",
    [
        ({"sections": ["reference"]}, "the reference section and a reference table go together"),
        ({"reference": REFERENCE}, "the reference section and a reference table go together"),
        ({"sections": ["reference"], "reference": {**REFERENCE, "score": "success"}}, "unknown score 'success'"),
        ({"sections": ["reference"], "reference": {**REFERENCE, "values": {"X": [1.0]}}}, r"values\.X must be"),
        ({"sections": ["reference"], "reference": {**REFERENCE, "values": {"X": [1.0, -2.0]}}}, r"values\.X must"),
        ({"sections": ["reference"], "reference": {**REFERENCE, "extra": 1}}, "unknown field 'extra'"),
        ({"sections": ["reference"], "reference": {k: v for k, v in REFERENCE.items() if k != "source"}}, "source"),
    ],
)
def test_bad_reference_tables_are_one_line(page: dict, match: str) -> None:
    with pytest.raises(PageSpecError, match=match) as exc:
        from_mapping(page, "t")
    assert "\n" not in str(exc.value)


def test_rule_consistent_needs_both_conditions() -> None:
    scores = np.array([480.0, 490.0, 495.0, 500.0, 500.0, 470.0, 500.0, 488.0, 499.0, 460.0])
    iqm, central, ok = judge(scores, 488.69, 16.11, reps=300)
    assert ok is True and central[0] <= 488.69 <= central[1]
    # Published mean outside our central 90%.
    assert judge(scores, 520.0, 50.0, reps=300)[2] is False
    # Inside the central 90% but the IQM's CI misses the published band entirely.
    spread_out = np.array([0.0, 0.0, 0.0, 500.0, 500.0, 500.0, 500.0, 500.0, 500.0, 500.0])
    _, c2, ok2 = judge(spread_out, 100.0, 0.0, reps=300)
    assert c2[0] <= 100.0 <= c2[1] and ok2 is False
    # A seed without a score is not judged on the others.
    assert judge(np.array([1.0, np.nan]), 1.0, 0.0, reps=100)[2] is None


def test_the_minatar_preset_copies_the_papers_dqn() -> None:
    pytest.importorskip("minatar", reason="the optional minatar extra is not installed")
    exp = expand(load_preset("minatar-dqn"))
    assert len(exp.cells) == 20 and len(exp.groups()) == 4  # 2 games x 2 groups of 5 seeds
    c = exp.cells[0].config
    assert (c["agent.network"], c["agent.optimizer"], c["agent.rmsprop_centered"]) == ("minatar", "rmsprop", True)
    assert (c["agent.lr"], c["agent.rmsprop_alpha"], c["agent.rmsprop_eps"]) == (2.5e-4, 0.95, 0.01)
    assert (c["agent.batch_size"], c["sampler.capacity"], c["agent.learning_starts"]) == (32, 100000, 5000)
    assert (c["agent.target_period"], c["agent.eps_decay_start"], c["agent.eps_decay_steps"]) == (1000, 5000, 100000)


@pytest.mark.parametrize("name", ["cleanrl-dqn", "zoo-dqn"])
def test_reference_presets_expand_with_their_published_settings(name: str) -> None:
    exp = expand(load_preset(name))
    assert len(exp.cells) == 20 and {c.seed for c in exp.cells} == set(range(10))
    by_task = {c.map: c.config for c in exp.cells}
    assert set(by_task) == {"CartPole-v1", "Acrobot-v1"}
    assert all(c["agent.reward_scale"] == 1.0 and c["agent.target_unit"] == "env_steps" for c in by_task.values())
    if name == "cleanrl-dqn":
        assert by_task["CartPole-v1"]["agent.hidden"] == [120, 84] and by_task["CartPole-v1"]["agent.loss"] == "mse"
    else:
        cp, ac = by_task["CartPole-v1"], by_task["Acrobot-v1"]
        assert (cp["agent.train_freq"], cp["agent.gradient_steps"], cp["agent.target_period"]) == (256, 128, 10)
        assert (ac["agent.train_freq"], ac["agent.gradient_steps"], ac["agent.target_period"]) == (4, 4, 250)
        assert cp["train.epochs"] * cp["train.epoch_steps"] == 50_000
        assert ac["train.epochs"] * ac["train.epoch_steps"] == 100_000


def test_a_reference_page_judges_each_task(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    toml = tmp_path / "ref.toml"
    toml.write_text(
        """
name = "ref"
runs = ["dqn:uniform"]
maps = ["CartPole-v1"]
seeds = "0-2"
[set]
"env.kind" = "gym"
"train.epochs" = 1
"train.epoch_steps" = 120
"agent.learning_starts" = 40
"agent.batch_size" = 16
"agent.hidden" = [16]
"sampler.capacity" = 300
"agent.reward_scale" = 1.0
[page]
sections = ["reference"]
[page.reference]
source = "a test"
score = "last100_return"
spread = "std"
values = { "CartPole-v1" = [20.0, 100.0], "Acrobot-v1" = [-90.0, 5.0] }
"""
    )
    store = str(tmp_path / "s.db")
    assert main(["bench", "--config", str(toml), "--store", store, "--quiet"]) == 0
    out = tmp_path / "lb"
    assert main(["leaderboard", "--store", store, "--out", str(out), "--reps", "100"]) == 0
    capsys.readouterr()
    page = (out / "ref.md").read_text()
    assert "## Against published numbers" in page and "Rule, fixed before the runs:" in page
    row = next(line for line in page.splitlines() if line.startswith("| CartPole-v1 | 3 |"))
    assert "**consistent**" in row or "**inconsistent**" in row
    assert "| Acrobot-v1 | 0 |" in page and "not judged (no run)" in page
    ref = page.split("## Against published numbers")[1].split("\n## ")[0]
    assert ref.count("| CartPole-v1 | ") == 4  # the verdict row and three seeds
    summary = (out / "reference.md").read_text()
    assert "Rule, fixed before the runs:" in summary
    assert "| [ref](ref.md) | CartPole-v1 | a test | 3 |" in summary and "| [ref](ref.md) | Acrobot-v1 |" in summary
    assert "[`data/reference.csv`](data/reference.csv)" in summary
    seeds = list(csv.DictReader((out / "data" / "reference.csv").open()))
    assert [(r["experiment"], r["task"], r["seed"]) for r in seeds] == [
        ("ref", "CartPole-v1", str(s)) for s in range(3)
    ]
    scores = [
        float(line.split(" | ")[2].strip(" |"))
        for line in ref.splitlines()
        if line.startswith("| CartPole-v1 | ") and line.count(" | ") == 2
    ]
    assert [round(float(r["score"]), 2) for r in seeds] == scores and {r["score_key"] for r in seeds} == {
        "last100_return"
    }
    assert {r["verdict"] for r in seeds} <= {"consistent", "inconsistent"} and seeds[0]["published"] == "20.0"
    # A later store without this experiment keeps its rows while its page is in the folder.
    other = str(tmp_path / "other.db")
    assert (
        main(
            ["bench", "--runs", "dqn", "--maps", "CartPole-v1", "--experiment", "x", "--store", other, "--quiet"]
            + [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]
        )
        == 0
    )
    assert main(["leaderboard", "--store", other, "--out", str(out), "--reps", "100"]) == 0
    assert (out / "reference.md").read_text().count("| [ref](ref.md) |") == 2
    assert len(list(csv.DictReader((out / "data" / "reference.csv").open()))) == 3
    # So does a page of another experiment of the same store, written alone.
    assert (
        main(
            ["bench", "--runs", "dqn", "--maps", "CartPole-v1", "--experiment", "y", "--store", store, "--quiet"]
            + [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]
        )
        == 0
    )
    assert main(["leaderboard", "--store", store, "--experiment", "y", "--out", str(out), "--reps", "100"]) == 0
    assert (out / "reference.md").read_text().count("| [ref](ref.md) |") == 2
    assert len(list(csv.DictReader((out / "data" / "reference.csv").open()))) == 3
