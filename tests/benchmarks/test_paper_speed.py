"""``perdpp microbench paper``: its figures, its reproducibility check, and the paper page's line quoting them.

The fast tests build a measurement by hand; one slow test runs the whole target on the
``quick`` preset (a smoke run: SB3 in two processes, the grid from nothing). Nothing here
asserts a time.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from perdpp.bench.leaderboard.sections import claims
from perdpp.bench.microbench import paper as mb


def _measurement(ratio_rate: float = 9000.0, quick: bool = False) -> dict:
    sb3 = {
        "processes": 2,
        "steps_each": 20_000,
        "wall_s": 30.0,
        "per_process_steps_per_s": [500.0, 500.0],
        "steps_per_s": 1000.0,
    }
    grid = {
        "preset": "paper",
        "workers": 2,
        "cells": 180,
        "env_steps": 9_000_000,
        "wall_s": 9_000_000 / ratio_rate,
        "steps_per_s": ratio_rate,
    }
    return {
        "date": "2026-12-18 12:00 UTC",
        "commit": "abcdef1234",
        "quick": quick,
        "machine": "cpu, 2 cores",
        "load_at_end": [1.0, 1.0, 1.0],
        "versions": {"torch": "x"},
        "sb3_before": sb3,
        "sb3_after": {**sb3, "steps_per_s": 1200.0},
        "sb3_steps_per_s": 1100.0,
        "grid": grid,
        "ratio": ratio_rate / 1100.0,
        "target": mb.TARGET,
        "reproduced": {"csv": "data/paper.csv", "shared": 180, "identical": 180, "differ": []},
        "command": mb.COMMAND,
    }


def test_the_sentence_gives_both_sb3_rates_the_ratio_and_the_verdict() -> None:
    text = mb.speed_sentence(_measurement(9000.0))
    assert "9,000,000 env steps in 16.7 min" in text and "1,000 env steps/s before the grid and 1,200 after" in text
    assert "8.2x faster (target >= 8x: met)" in text and mb.COMMAND in text
    assert "(target >= 8x: not met)" in mb.speed_sentence(_measurement(5000.0))


def test_the_page_has_a_row_per_measurement_and_the_reproducibility_line() -> None:
    text = mb.page(_measurement())
    assert "| SB3 DQN before (2 processes) | 40,000 | 30.0 | 1,000 |" in text
    assert "| SB3 DQN after (2 processes) |" in text and "| `paper` preset, 180 runs, --workers 2 |" in text
    assert "of the 180 cells also in `paper.csv`, 180 have the same final success" in text


def test_the_fresh_grid_is_compared_with_the_committed_csv_cell_by_cell(tmp_path: Path) -> None:
    path = tmp_path / "paper.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, ["config_hash", "seed", "final_success"])
        w.writeheader()
        w.writerows(
            [
                {"config_hash": "h", "seed": 0, "final_success": repr(0.1 + 0.2)},
                {"config_hash": "h", "seed": 1, "final_success": "0.5"},
                {"config_hash": "g", "seed": 0, "final_success": "0.25"},
            ]
        )
    got = mb.compare_csv({"h:0": 0.1 + 0.2, "h:1": 0.5000000000000001, "k:0": 1.0}, path)
    assert got["shared"] == 2 and got["identical"] == 1 and got["differ"] == ["h:1"]
    assert mb.compare_csv({}, tmp_path / "absent.csv") is None


def test_the_paper_page_quotes_the_measurement_beside_it_and_ignores_a_quick_one(tmp_path: Path) -> None:
    assert "not measured beside these pages" in claims.speed_lines(tmp_path)[0]
    (tmp_path / "data").mkdir()
    (tmp_path / mb.DATA).write_text(json.dumps(_measurement()))
    line = claims.speed_lines(tmp_path)[0]
    assert line.startswith("Speed against Stable-Baselines3 ([`microbench-paper.md`](microbench-paper.md)): ")
    assert "8.2x faster" in line
    (tmp_path / mb.DATA).write_text(json.dumps(_measurement(quick=True)))
    assert "not measured" in claims.speed_lines(tmp_path)[0]


@pytest.mark.slow
def test_the_quick_run_measures_sb3_twice_and_the_grid_once(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    text = mb.run(tmp_path / f"{mb.PAGE}.md", quick=True)
    m = json.loads((tmp_path / mb.DATA).read_text())
    assert m["quick"] and m["grid"]["preset"] == "quick" and m["grid"]["cells"] > 0
    assert m["sb3_before"]["steps_per_s"] > 0 and m["sb3_after"]["steps_per_s"] > 0 and m["ratio"] > 0
    assert "QUICK run" in text and mb.load(tmp_path) is None
