"""Gymnasium ids in a bench grid (``maps`` with ``env.kind=gym``): cells, store, export, import and the page."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from perdpp.bench.cli import main
from perdpp.bench.grid import GridError, GridSpec, expand

SETS = [
    "env.kind=gym",
    "train.epochs=1",
    "train.epoch_steps=120",
    "agent.learning_starts=40",
    "agent.batch_size=16",
    "agent.hidden=16",
    "sampler.capacity=300",
]


def test_gym_ids_are_maps_of_a_gym_grid() -> None:
    spec = GridSpec(runs=["dqn:uniform", "dqn:per"], maps=["CartPole-v1", "Acrobot-v1"], seeds="0-1")
    spec.set = {"env.kind": "gym"}
    cells = expand(spec).cells
    assert len(cells) == 8 and {c.map for c in cells} == {"CartPole-v1", "Acrobot-v1"}
    assert all(c.config["env.kind"] == "gym" and c.config["env.map"] == c.map for c in cells)
    digests = {c.map: c.task_digest for c in cells}
    assert len(set(digests.values())) == 2


@pytest.mark.parametrize(
    "maps,sets,match",
    [
        (["CartPole-v1"], {}, r"\(a Gymnasium id: set env\.kind=gym\)"),
        (["CartPol-v1"], {"env.kind": "gym"}, r"unknown Gymnasium id 'CartPol-v1'"),
        (["map1"], {"env.kind": "gym"}, r"unknown Gymnasium id 'map1'"),
        (["CartPole-v1"], {"env.kind": "gym", "env.max_episode_steps": 50}, r"env\.max_episode_steps"),
    ],
)
def test_bad_gym_grids_raise_one_line(maps: list[str], sets: dict, match: str) -> None:
    with pytest.raises(GridError, match=match) as exc:
        expand(GridSpec(runs=["dqn"], maps=maps, set=sets))
    assert "\n" not in str(exc.value)


def test_bench_stores_exports_and_pages_a_gym_grid(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = str(tmp_path / "s.db")
    argv = ["bench", "--runs", "dqn:uniform,elastic:uniform", "--maps", "CartPole-v1", "--seeds", "0-1"]
    argv += [x for s in SETS for x in ("--set", s)]
    assert main([*argv, "--store", store, "--experiment", "gym", "--quiet"]) == 0
    capsys.readouterr()

    assert main(["export", "--store", store, "--rliable", str(tmp_path / "r.json")]) == 0
    scores = json.loads((tmp_path / "r.json").read_text())
    assert scores["metric"] == "final_return" and scores["tasks"] == ["CartPole-v1"]
    assert all(len(v) == 2 and all(row[0] > 0 for row in v) for v in scores["scores"].values())

    assert main(["export", "--store", store, "--csv", str(tmp_path / "csv")]) == 0
    header, *rows = (tmp_path / "csv" / "results.csv").read_text().splitlines()
    col = header.split(",").index("final_return")
    assert len(rows) == 4 and all(float(r.split(",")[col]) > 0 for r in rows)

    jsonl = tmp_path / "cells.jsonl.xz"
    assert main(["export", "--store", store, "--jsonl", str(jsonl)]) == 0
    assert main(["import", str(jsonl), "--store", str(tmp_path / "copy.db")]) == 0

    out = tmp_path / "lb"
    assert main(["leaderboard", "--store", store, "--out", str(out), "--reps", "100"]) == 0
    page = (out / "gym.md").read_text()
    assert "## Gymnasium tasks" in page and "### CartPole-v1 (time limit 500 steps)" in page
    assert "| dqn+uniform | 2 |" in page and "| elastic+uniform | 2 |" in page
