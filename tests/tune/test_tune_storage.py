"""Storage targets: journal paths, RDB URLs with heartbeat, and a 2-worker study on real PostgreSQL."""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from perdpp.bench.tune.storage import HEARTBEAT_S, _rdb_url, kind, open_storage

from tune_helpers import run_cli, summary, tune_cmd

PG_URL = os.environ.get("PERDPP_TEST_POSTGRES_URL")


def test_kind_and_driver_fallback() -> None:
    assert kind("results/tune.log") == "journal"
    assert kind("postgresql://u@127.0.0.1:5432/db") == "rdb"
    assert kind("sqlite:///x.db") == "rdb"
    url = _rdb_url("postgres://u@h/db")
    assert url.startswith(("postgresql://", "postgresql+psycopg2://"))


def test_storage_errors_are_one_line(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="SQLite is unsafe with several workers"):
        open_storage(f"sqlite:///{tmp_path / 'x.db'}", workers=2)
    with pytest.raises(ValueError, match="is a folder"):
        open_storage(str(tmp_path))
    with pytest.raises(ValueError, match="cannot open"):
        open_storage("postgresql://nobody@127.0.0.1:1/none")


def test_rdb_storage_runs_a_study_with_heartbeat(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'one.db'}"
    storage = open_storage(url)
    assert isinstance(storage, optuna.storages.RDBStorage)
    assert storage.heartbeat_interval == HEARTBEAT_S
    proc = run_cli(tune_cmd(url, "sq", "--trials", "3", "--maps", "map1", "--epochs", "3", "--seeds", "0"))
    assert proc.returncode == 0, proc.stderr
    assert summary(proc)["finished"] == 3


@pytest.mark.skipif(not PG_URL, reason="PERDPP_TEST_POSTGRES_URL not set (.ci/postgres.sh start gives one)")
def test_two_workers_on_postgresql() -> None:
    study = f"pg-{uuid.uuid4().hex[:8]}"  # the database outlives one run of the tests
    cmd = tune_cmd(
        PG_URL, study, "--workers", "2", "--trials", "8", "--maps", "map1,map2", "--epochs", "4", "--seeds", "0-1"
    )
    proc = run_cli(cmd)
    assert proc.returncode == 0, proc.stderr
    trials = optuna.load_study(study_name=study, storage=open_storage(PG_URL)).get_trials()
    done = [t for t in trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    assert 8 <= len(done) <= 9
    assert all(t.state in (TrialState.COMPLETE, TrialState.PRUNED) for t in trials)
    assert len({t.user_attrs["worker"]["pid"] for t in trials}) == 2
    # A second machine running the same command finds the total reached and adds nothing.
    again = run_cli(cmd)
    assert again.returncode == 0 and summary(again)["finished"] == len(done)
