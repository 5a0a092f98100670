"""A saved run that is damaged or inconsistent is refused in one line (exit 2), never evaluated."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from perdpp.bench.cli import main

FAST = [
    "--set",
    "env.max_episode_steps=20",
    "--set",
    "train.epoch_steps=40",
    "--set",
    "agent.learning_starts=40",
    "--set",
    "agent.hidden=8",
]


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("run") / "run"
    assert main(["train", "--agent", "dqn", "--seeds", "0,2", "--epochs", "1", "--quiet", "--save", str(d), *FAST]) == 0
    return d


def _blob(d: Path) -> dict:
    return torch.load(d / "networks.pt", weights_only=True)


def _put(d: Path, blob: object) -> None:
    torch.save(blob, d / "networks.pt")


def _random_bytes(d: Path) -> None:
    (d / "networks.pt").write_bytes(os.urandom(3000))


def _missing_key(d: Path) -> None:
    b = _blob(d)
    del b["params"]
    _put(d, b)


def _wrong_shape(d: Path) -> None:
    b = _blob(d)
    b["params"][0] = b["params"][0][:, :3]
    _put(d, b)


def _wrong_dtype(d: Path) -> None:
    b = _blob(d)
    b["params"][2] = b["params"][2].to(torch.int64)
    _put(d, b)


def _nan_weights(d: Path) -> None:
    b = _blob(d)
    b["params"][1][0, 0, 0] = float("nan")
    _put(d, b)


def _seed_mismatch(d: Path) -> None:
    b = _blob(d)
    b["seeds"] = [0, 3]
    _put(d, b)


def _config_list(d: Path) -> None:
    (d / "config.json").write_text("[1, 2]\n")


def _results_garbage(d: Path) -> None:
    first = (d / "results.jsonl").read_text().splitlines()[0]
    (d / "results.jsonl").write_text(first + "\n[3]\n")


def _not_a_dict(d: Path) -> None:
    _put(d, [torch.zeros(2)])


CASES: dict[str, tuple[Callable[[Path], None], str]] = {
    "random bytes": (_random_bytes, "networks.pt is not a saved checkpoint"),
    "missing key": (_missing_key, "networks.pt: missing 'params'"),
    "wrong shape": (_wrong_shape, "networks.pt: params[0] has shape"),
    "wrong dtype": (_wrong_dtype, "networks.pt: params[2] is torch.int64"),
    "nan weights": (_nan_weights, "networks.pt: params[1] holds NaN or infinite weights"),
    "seed mismatch": (_seed_mismatch, "networks.pt holds seeds [0, 3] but results.jsonl seeds [0, 2]"),
    "config list": (_config_list, "config.json is not"),
    "results garbage": (_results_garbage, "results.jsonl line 2"),
    "not a dict": (_not_a_dict, "networks.pt is not"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_damaged_saved_run_is_one_line_exit_2(
    case: str, saved: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "copy"
    shutil.copytree(saved, d)
    damage, message = CASES[case]
    damage(d)
    code = main(["eval", str(d), "--json"])
    captured = capsys.readouterr()
    assert code == 2, captured.out
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert message in lines[0] and str(d) in lines[0], lines[0]
    assert captured.out == ""


def test_intact_saved_run_still_evaluates(saved: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", str(saved), "--json"]) == 0
    assert [s["seed"] for s in json.loads(capsys.readouterr().out)["seeds"]] == [0, 2]


@pytest.mark.parametrize("kind", ["file", "run", "under a file"])
def test_existing_save_target_is_refused_before_training(
    kind: str, saved: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from perdpp import agents

    target = {"file": tmp_path / "f", "run": saved, "under a file": tmp_path / "f" / "run"}[kind]
    (tmp_path / "f").write_text("x")
    before = {p.name: p.read_bytes() for p in saved.iterdir()}
    monkeypatch.setattr(agents, "train_group", lambda *a, **k: pytest.fail("trained before checking --save"))
    code = main(["train", "--agent", "dqn", "--seeds", "0", "--epochs", "1", "--quiet", "--save", str(target), *FAST])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and f"--save {target}" in err, err
    assert {p.name: p.read_bytes() for p in saved.iterdir()} == before and (tmp_path / "f").read_text() == "x"
