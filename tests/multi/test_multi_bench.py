"""Multi-agent cells in ``perdpp bench``: planning, training into the store, resume, leaderboard, export."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from perdpp.bench.cli import main
from perdpp.bench.grid import GridError, GridSpec, expand, load_preset
from perdpp.bench.store import Store

TINY = [
    "--set",
    "train.epochs=2",
    "--set",
    "train.epoch_steps=100",
    "--set",
    "train.final_window=1",
    "--set",
    "agent.learning_starts=50",
    "--set",
    "env.max_episode_steps=50",
]
MULTI = ["--set", "env.kind=multi"]


def _bench(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(["bench", "--quiet", *args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_grid_plans_multi_cells_with_their_own_hashes() -> None:
    single = expand(GridSpec(runs=["dqn"], maps=["map2"], seeds="0"))
    multi = expand(
        GridSpec(runs=["dqn"], maps=["map2", "multi_cross"], seeds="0-1", set={"env.kind": "multi", "env.agents": 3})
    )
    hashes = {c.config_hash for c in multi.cells}
    assert len(multi.cells) == 4 and len(hashes) == 2
    assert single.cells[0].config_hash not in hashes
    assert all(c.config["env.kind"] == "multi" for c in multi.cells)
    placed = expand(
        GridSpec(
            runs=["dqn"], maps=["map2"], seeds="0", sweep={"env.placement_seed": [0, 1]}, set={"env.kind": "multi"}
        )
    )
    assert len({c.config_hash for c in placed.cells}) == 2
    assert load_preset("multi").set["env.kind"] == "multi"


@pytest.mark.parametrize(
    "spec, match",
    [
        (GridSpec(maps=["multi_cross"]), r"unknown map 'multi_cross'.*\(a multi-agent map: set env\.kind=multi\)"),
        (GridSpec(maps=["multi_pair"], set={"env.kind": "multi", "env.agents": 5}), r"multi_pair.*at most 2"),
        (GridSpec(maps=["nowhere"], set={"env.kind": "multi"}), r"unknown map 'nowhere'.*multi_pair, multi_cross"),
        (GridSpec(maps=["map1"], set={"env.agents": 2}), r"env\.agents: only meaningful with env\.kind=multi"),
        (GridSpec(maps=["map1"], eval_maps=["map2"], set={"env.kind": "multi"}), r"eval_maps: .*single-agent only"),
    ],
)
def test_bad_multi_grids_are_one_line_errors(spec: GridSpec, match: str) -> None:
    with pytest.raises(GridError, match=match) as info:
        expand(spec)
    assert "\n" not in str(info.value)


def test_bad_multi_grid_from_the_cli_exits_2_and_creates_no_store(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = tmp_path / "s.db"
    code, _, err = _bench(capsys, "--store", str(store), "--maps", "multi_pair", *MULTI, "--set", "env.agents=7")
    assert code == 2 and "at most 2" in err and err.count("\n") == 1 and not store.exists()


def test_multi_cells_train_into_the_store_resume_and_show_on_the_leaderboard(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = tmp_path / "s.db"
    grid = [
        "--store",
        str(store),
        "--experiment",
        "mix",
        "--runs",
        "dqn:uniform,pded",
        "--maps",
        "multi_pair",
        "--seeds",
        "0-1",
        *MULTI,
        *TINY,
    ]
    code, _, err = _bench(capsys, *grid)
    assert code == 0, err
    s = Store(store)
    try:
        runs = s.runs("mix")
    finally:
        s.close()
    assert len(runs) == 4
    for r in runs:
        res = r["result"]
        assert r["map"] == "multi_pair" and r["config"]["env.kind"] == "multi"
        assert res["k"] == 2 and res["sum_optimal_length"] == 9 and "final_success" not in res
        assert len(res["final_paths"]) == 2 and r["map_digest"] == res["map_digest"]
    # A bench cell is the run agents.train gives for the same config and lockstep group.
    from perdpp.agents import train
    from perdpp.agents.config import from_flat

    dqn = [r for r in runs if r["label"] == "dqn+uniform"]
    direct = [r.to_dict() for r in train(from_flat(dqn[0]["config"]), [0, 1])]

    def timeless(curve: list[dict]) -> list[dict]:
        return [{k: v for k, v in ep.items() if not k.endswith("_s")} for ep in json.loads(json.dumps(curve))]

    for r, d in zip(dqn, direct):
        assert timeless(r["result"]["curve"]) == timeless(d["curve"])
        assert r["result"]["final_paths"] == d["final_paths"]
    # Same grid again: nothing to do, nothing duplicated.
    code, _, err = _bench(capsys, *grid)
    assert code == 0
    s = Store(store)
    try:
        assert len(s.runs("mix")) == 4 and not s.stale_cells({})
    finally:
        s.close()
    out = tmp_path / "lb"
    assert main(["leaderboard", "--store", str(store), "--out", str(out), "--reps", "200"]) == 0
    capsys.readouterr()
    page = (out / "mix.md").read_text()
    assert "## Multi-agent maze" in page and "### multi_pair (2 agents)" in page
    assert re.search(r"\| dqn\+uniform \| 2 \| [\d.]+ \[", page) and "| pded vs dqn+uniform |" in page
    assert page.split("### Every seed (multi-agent)")[1].count("| multi_pair |") == 4
    assert "No finished runs yet" not in page and "(4 runs)" in page
    code = main(["export", "--store", str(store), "--csv", str(tmp_path / "csv")])
    capsys.readouterr()
    assert code == 0
    assert len((tmp_path / "csv" / "results.csv").read_text().splitlines()) == 1 + 4


def test_one_experiment_with_single_and_multi_cells_has_both_sections(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tmp_path / "both.toml"
    spec.write_text(
        'name = "both"\nruns = ["dqn:uniform"]\nmaps = ["map2"]\nseeds = "0-1"\n'
        '[set]\n"train.epochs" = 2\n"train.epoch_steps" = 100\n"train.final_window" = 1\n'
        '"agent.learning_starts" = 50\n"env.max_episode_steps" = 50\n'
        '[sweep]\n"env.kind" = ["single", "multi"]\n'
    )
    store = tmp_path / "s.db"
    code, _, err = _bench(capsys, "--store", str(store), "--config", str(spec))
    assert code == 0, err
    out = tmp_path / "lb"
    assert main(["leaderboard", "--store", str(store), "--out", str(out), "--reps", "200"]) == 0
    capsys.readouterr()
    page = (out / "both.md").read_text()
    single_part, multi_part = page.split("## Multi-agent maze")
    assert "## Map 2 (map2)" in single_part and "env.kind=multi" not in single_part.split("## Every seed")[-1]
    assert "### map2+k3@0 (3 agents)" in multi_part and "| dqn+uniform [env.kind=multi] | 2 |" in multi_part
    assert "![joint success curves on map2+k3@0](both_figures/multi_curves_" in multi_part
    assert list((out / "both_figures").glob("multi_curves_*.png"))


def test_multi_leaderboard_train_commands_spell_the_multi_keys_as_flags() -> None:
    from perdpp.agents.config import build
    from perdpp.bench.leaderboard.multi_page import group_rows, train_commands

    cfg = build(
        "dqn",
        overrides={"env.kind": "multi", "env.map": "map2", "env.agents": 4, "env.placement_seed": 3, "train.epochs": 7},
    )
    row = {"agent": "dqn", "sampler": "uniform", "map": "map2+k4@3", "seed": 0, "config": cfg.flat()}
    (cmd,) = train_commands(group_rows([row]))
    assert cmd == (
        "perdpp train --env multi --agent dqn --map map2 --num-agents 4 --placement-seed 3 --seeds 0 "
        "--set train.epochs=7 --json"
    )
    json.dumps(row)
