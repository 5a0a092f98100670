"""A journal file that an interrupted write left torn, or that a refused run must not touch."""

from __future__ import annotations

import os
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from perdpp.bench.tune.storage import open_storage

from tune_helpers import run_cli, summary, tune_cmd

BASE = ["--maps", "map1", "--epochs", "3", "--seeds", "0", "--pruner", "none"]


def _finished(storage: Path, study: str) -> int:
    trials = optuna.load_study(study_name=study, storage=open_storage(str(storage))).get_trials()
    return sum(t.state == TrialState.COMPLETE for t in trials)


def test_torn_last_record_is_cut_off_and_the_study_resumes(storage: Path) -> None:
    assert run_cli(tune_cmd(storage, "torn", "--trials", "2", *BASE)).returncode == 0
    with open(storage, "r+b") as f:  # as `truncate -s -40`: a write cut short by a crash
        f.truncate(os.path.getsize(storage) - 40)
    again = run_cli(tune_cmd(storage, "torn", "--trials", "3", *BASE))
    assert again.returncode == 0, again.stderr
    notice = [ln for ln in again.stderr.splitlines() if "torn" in ln]
    assert len(notice) == 1 and str(storage) in notice[0]
    assert storage.read_bytes().endswith(b"\n")
    # Every later command reads the journal, and the study reached its count.
    assert summary(again)["finished"] == 3
    third = run_cli(tune_cmd(storage, "torn", "--trials", "4", *BASE))
    assert third.returncode == 0, third.stderr
    assert not [ln for ln in third.stderr.splitlines() if "torn" in ln]
    report = run_cli(["tune-report", "--study", "torn", "--storage", str(storage), "--out", str(storage.parent / "r")])
    assert report.returncode == 0, report.stderr


def test_damaged_record_mid_journal_is_one_line(storage: Path) -> None:
    assert run_cli(tune_cmd(storage, "mid", "--trials", "1", *BASE)).returncode == 0
    lines = storage.read_bytes().splitlines(keepends=True)
    lines[1] = lines[1][: len(lines[1]) // 2] + b"\n"
    storage.write_bytes(b"".join(lines))
    proc = run_cli(tune_cmd(storage, "mid", "--trials", "2", *BASE))
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and str(storage) in proc.stderr and "line 2" in proc.stderr


@pytest.mark.parametrize("other", [["--seeds", "0-1"], ["--epochs", "4"]])
def test_refused_run_appends_nothing(storage: Path, other: list[str]) -> None:
    assert run_cli(tune_cmd(storage, "same", "--trials", "1", *BASE)).returncode == 0
    before = storage.read_bytes()
    args = [*BASE]
    for i in range(0, len(other), 2):
        args[args.index(other[i]) + 1] = other[i + 1]
    refused = run_cli(tune_cmd(storage, "same", "--trials", "2", *args))
    assert refused.returncode == 2
    assert storage.read_bytes() == before
    assert _finished(storage, "same") == 1
