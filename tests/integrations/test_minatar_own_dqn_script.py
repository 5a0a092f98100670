"""tests/external/minatar_own_dqn.py: runs a MinAtar checkout's examples/dqn.py seed by seed and resumes."""

from __future__ import annotations

import csv
import importlib.util
import math
import sys
import types
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "external" / "minatar_own_dqn.py"

# A stand-in for examples/dqn.py with its interface: module constants, dqn(env, replay_off,
# target_off, output_file_name) saving the returns and frame stamps with torch.save.
FAKE_DQN = """
import random
import torch
NUM_FRAMES = 5000000
def dqn(env, replay_off, target_off, output_file_name):
    returns, stamps, t = [], [], 0
    while t < NUM_FRAMES:
        t = min(t + 50000, NUM_FRAMES)
        returns.append(float(env.seeded) + random.random())
        stamps.append(t)
    torch.save({"returns": returns, "frame_stamps": stamps}, output_file_name + "_data_and_weights")
"""


def _load():  # noqa: ANN202
    spec = importlib.util.spec_from_file_location("minatar_own_dqn", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _Env:
    def __init__(self, game: str) -> None:
        self.game = game
        self.seeded = -1

    def seed(self, seed: int) -> None:
        self.seeded = seed


@pytest.fixture
def checkout(tmp_path, monkeypatch):  # noqa: ANN001, ANN201
    (tmp_path / "src" / "examples").mkdir(parents=True)
    (tmp_path / "src" / "examples" / "dqn.py").write_text(FAKE_DQN)
    monkeypatch.setitem(sys.modules, "minatar", types.SimpleNamespace(Environment=_Env))
    return tmp_path / "src"


def test_parse_seeds_and_last100_window() -> None:
    m = _load()
    assert m.parse_seeds("0-2,5") == [0, 1, 2, 5]
    returns = [float(g) for g in range(150)]
    stamps = [1000 * (i + 1) for i in range(150)]
    assert m.last100_at(returns, stamps, 150_000) == sum(range(50, 150)) / 100
    assert m.last100_at(returns, stamps, 20_000) == sum(range(20)) / 20
    assert math.isnan(m.last100_at(returns, stamps, 500))  # no episode had ended


def test_each_seed_appends_one_row_and_a_rerun_skips_it(checkout, tmp_path, capsys) -> None:  # noqa: ANN001
    m = _load()
    out = tmp_path / "own.csv"
    assert m.main(["--source", str(checkout), "--seeds", "0-1", "--frames", "300000", "--out", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert [(r["game"], r["seed"], r["frames"], r["episodes"]) for r in rows] == [
        ("breakout", "0", "300000", "6"),
        ("breakout", "1", "300000", "6"),
    ]
    # The environment got the seed (the fake's return is seed + U[0, 1)).
    assert 0.0 <= float(rows[0]["last100_return"]) < 1.0 <= float(rows[1]["last100_return"]) < 2.0
    assert float(rows[0]["last100_at_100k"]) < 1.0
    assert m.main(["--source", str(checkout), "--seeds", "0-2", "--frames", "300000", "--out", str(out)]) == 0
    assert "seed 0: already in" in capsys.readouterr().out
    assert [r["seed"] for r in csv.DictReader(out.open())] == ["0", "1", "2"]


def test_a_missing_checkout_exits_2_with_one_line(tmp_path, capsys) -> None:  # noqa: ANN001
    m = _load()
    assert m.main(["--source", str(tmp_path), "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "examples/dqn.py" in err
    assert not (tmp_path / "o.csv").exists()
