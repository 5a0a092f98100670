"""Finding trials whose worker died, and retrying failed trials without duplicates."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import optuna
from optuna.trial import TrialState

from perdpp.bench.tune.owner import worker_gone, worker_identity
from perdpp.bench.tune.recovery import recover
from perdpp.bench.tune.storage import MAX_RETRY, open_storage


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_worker_gone() -> None:
    me = worker_identity()
    assert me["pid"] == os.getpid() and me["host"] == socket.gethostname()
    assert not worker_gone(me)
    assert worker_gone({**me, "pid": _dead_pid()})
    assert not worker_gone({**me, "host": "some-other-machine", "pid": _dead_pid()})  # cannot tell: alive
    if me["start"] is not None:  # Linux: a reused pid is not the old worker
        assert worker_gone({**me, "start": int(me["start"]) - 1})


def _study(path: Path) -> optuna.Study:
    return optuna.create_study(storage=open_storage(str(path)), study_name="r", direction="maximize")


def test_recover_fails_dead_workers_trials_and_retries_each_once(tmp_path: Path) -> None:
    path = tmp_path / "t.log"
    study = _study(path)
    dist = optuna.distributions.FloatDistribution(0.0, 1.0)
    dead = study.ask({"sampler.alpha": dist})
    dead.set_user_attr("worker", {**worker_identity(), "pid": _dead_pid()})
    alive = study.ask({"sampler.alpha": dist})
    alive.set_user_attr("worker", worker_identity())  # this process: still running, left alone
    interrupted = study.ask({"sampler.alpha": dist})
    study.tell(interrupted, state=TrialState.FAIL)  # as Optuna records a Ctrl-C

    report = recover(study, str(path))
    assert report.failed == [dead.number]
    assert sorted(report.retried) == sorted([dead.number, interrupted.number])
    trials = {t.number: t for t in study.get_trials()}
    assert trials[dead.number].state == TrialState.FAIL
    assert trials[alive.number].state == TrialState.RUNNING
    waiting = [t for t in trials.values() if t.state == TrialState.WAITING]
    assert sorted(t.user_attrs["retry_of"] for t in waiting) == sorted(report.retried)
    # A second recovery (say, a second command started at once) adds nothing.
    assert recover(study, str(path)).retried == []
    # The retry replays the failed trial's parameters.
    retry = study.ask({"sampler.alpha": dist})
    assert retry.params["sampler.alpha"] in (
        trials[dead.number].params["sampler.alpha"],
        trials[interrupted.number].params["sampler.alpha"],
    )


def test_retries_stop_after_max_retry(tmp_path: Path) -> None:
    path = tmp_path / "t.log"
    study = _study(path)
    dist = {"sampler.alpha": optuna.distributions.FloatDistribution(0.0, 1.0)}
    t = study.ask(dist)
    study.tell(t, state=TrialState.FAIL)
    for _ in range(MAX_RETRY + 2):
        recover(study, str(path))
        for w in study.get_trials(states=(TrialState.WAITING,)):
            retry = study.ask(dist)
            assert retry.number == w.number
            study.tell(retry, state=TrialState.FAIL)  # the same parameters keep failing
    fails = study.get_trials(states=(TrialState.FAIL,))
    assert len(fails) == 1 + MAX_RETRY


def test_running_trial_without_owner_is_failed_only_when_old(tmp_path: Path, monkeypatch) -> None:
    import perdpp.bench.tune.recovery as recovery

    path = tmp_path / "t.log"
    study = _study(path)
    orphan = study.ask({"sampler.alpha": optuna.distributions.FloatDistribution(0.0, 1.0)})
    assert recover(study, str(path)).failed == []  # just started: its worker may be about to record itself
    monkeypatch.setattr(recovery, "ORPHAN_AFTER_S", 0.0)
    report = recover(study, str(path))
    assert report.failed == [orphan.number] and report.retried == [orphan.number]
