"""``perdpp leaderboard --multi``: the multi-agent page from ``perdpp train --env multi --json`` output."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest

from perdpp.bench.cli import main

FAST = [
    "--epochs",
    "2",
    "--set",
    "train.epoch_steps=100",
    "--set",
    "agent.learning_starts=50",
    "--set",
    "env.max_episode_steps=50",
    "--set",
    "train.final_window=1",
    "--quiet",
    "--json",
]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    out = tmp_path_factory.mktemp("multi")
    files = []
    for agent in ("dqn", "pded"):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            assert (
                main(["train", "--env", "multi", "--agent", agent, "--map", "multi_pair", "--seeds", "0-2", *FAST]) == 0
            )
        f = out / f"{agent}.jsonl"
        f.write_text(buf.getvalue())
        files.append(f)
    return files


def test_multi_page_has_a_row_per_agent_every_seed_and_the_comparison(runs: list[Path], tmp_path: Path) -> None:
    assert main(["leaderboard", "--multi", *map(str, runs), "--out", str(tmp_path), "--reps", "200"]) == 0
    page = (tmp_path / "multi.md").read_text()
    assert "## multi_pair (2 agents)" in page
    assert "| dqn+uniform | 3 |" in page and "| pded | 3 |" in page
    assert "pded vs dqn+uniform" in page
    # the page says how to rerun each row, with the keys that differ from the defaults
    assert (
        "`perdpp train --env multi --agent dqn --map multi_pair --seeds 0,1,2 --set agent.learning_starts=50 "
        "--set env.max_episode_steps=50 --set train.epoch_steps=100 --set train.epochs=2 "
        "--set train.final_window=1 --json`"
    ) in page
    every = page.split("## Every seed")[1]
    assert sum(1 for line in every.splitlines() if line.startswith("| multi_pair |")) == 6


def test_multi_page_rejects_files_that_are_not_multi_results(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"final_success": 0.5}\n')
    assert main(["leaderboard", "--multi", str(bad), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "bad.jsonl:1: not a multi-agent result" in err and len(err.strip().splitlines()) == 1
    assert main(["leaderboard", "--multi", str(tmp_path / "missing.jsonl"), "--out", str(tmp_path)]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert not (tmp_path / "multi.md").exists()
