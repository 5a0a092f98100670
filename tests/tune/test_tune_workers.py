"""Worker processes on a journal file: trial counts, resume after SIGKILL, no trial lost."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import optuna
from optuna.trial import TrialState

from perdpp.bench.tune.storage import open_storage

from tune_helpers import run_cli, summary, tune_cmd

FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)


def _trials(storage: Path, study: str) -> list[optuna.trial.FrozenTrial]:
    return optuna.load_study(study_name=study, storage=open_storage(str(storage))).get_trials()


def test_two_workers_finish_the_requested_trials(storage: Path) -> None:
    proc = run_cli(
        tune_cmd(
            storage, "w2", "--workers", "2", "--trials", "10", "--maps", "map1,map2", "--epochs", "5", "--seeds", "0-1"
        )
    )
    assert proc.returncode == 0, proc.stderr
    trials = _trials(storage, "w2")
    done = [t for t in trials if t.state in FINISHED]
    # Never fewer than asked; at most workers - 1 more when both pass the count at once.
    assert 10 <= len(done) <= 11
    assert all(t.state in FINISHED for t in trials), [t.state for t in trials]  # none failed, none left running
    assert sorted(t.number for t in trials) == list(range(len(trials)))
    pids = {t.user_attrs["worker"]["pid"] for t in trials}
    assert len(pids) == 2  # both workers did trials
    # Each worker has its own TPE seed: their random startup trials do not repeat each other.
    assert len({tuple(sorted(t.params.items())) for t in trials}) == len(trials)
    assert summary(proc)["finished"] == len(done)
    # The same command again has nothing left to do.
    again = run_cli(
        tune_cmd(
            storage, "w2", "--workers", "2", "--trials", "10", "--maps", "map1,map2", "--epochs", "5", "--seeds", "0-1"
        )
    )
    assert again.returncode == 0, again.stderr
    assert len(_trials(storage, "w2")) == len(trials)


def test_sigkilled_study_resumes_to_completion_with_the_same_command(storage: Path) -> None:
    cmd = tune_cmd(
        storage,
        "kill",
        "--workers",
        "2",
        "--trials",
        "8",
        "--maps",
        "map1,map2",
        "--epochs",
        "5",
        "--seeds",
        "0-1",
        "--pruner",
        "none",
    )
    # Each worker SIGKILLs itself once its third trial has reported one epoch.
    dead = run_cli(cmd, env={"PERDPP_TEST_DIE_AFTER_TRIALS": "2"})
    assert dead.returncode == 1
    assert "rerun the same command to resume" in dead.stderr
    assert summary(dead)["worker_exits"] == [-9, -9]
    before = _trials(storage, "kill")
    # The command saw its workers die: their trials are failed and queued again at once.
    running = [t for t in before if t.state == TrialState.FAIL]
    assert not [t for t in before if t.state == TrialState.RUNNING]
    assert sorted(summary(dead)["recovered_failed"]) == sorted(t.number for t in running)
    assert len(running) == 2 and sum(t.state == TrialState.COMPLETE for t in before) == 4
    assert all(len(t.intermediate_values) == 1 for t in running)  # died mid-trial, as a crash would

    resumed = run_cli(cmd)
    assert resumed.returncode == 0, resumed.stderr
    after = _trials(storage, "kill")
    by_number = {t.number: t for t in after}
    assert 8 <= sum(t.state in FINISHED for t in after) <= 9
    assert not [t for t in after if t.state == TrialState.RUNNING]
    # None lost: each killed trial is FAIL now and its parameters were run again to the end.
    for t in running:
        assert by_number[t.number].state == TrialState.FAIL
        # Its retries: a retry queued while the first command's other worker was still alive may
        # have died with that worker too, and been retried in turn. Exactly one of the chain completes.
        chain, frontier = [], {t.number}
        while frontier:
            nxt = [r for r in after if r.user_attrs.get("retry_of") in frontier]
            chain += nxt
            frontier = {r.number for r in nxt}
        assert [r.state for r in chain].count(TrialState.COMPLETE) == 1
        assert all(r.state in (TrialState.COMPLETE, TrialState.FAIL) for r in chain)
        assert all(r.params == t.params for r in chain)
    # Finished trials before the kill were kept as they were.
    for t in before:
        if t.state == TrialState.COMPLETE:
            assert by_number[t.number].value == t.value


def test_bad_space_gets_pruned(storage: Path, tmp_path: Path) -> None:
    # lr above 0.01 collapses the synthetic success rate: about half of this space is hopeless.
    space = tmp_path / "bad.toml"
    space.write_text("[agent.lr]\nlow = 1e-4\nhigh = 1.0\nlog = true\n")
    base = ["--trials", "16", "--maps", "map1,map2", "--epochs", "8", "--seeds", "0-1", "--space", str(space)]
    proc = run_cli(tune_cmd(storage, "bad", *base))
    assert proc.returncode == 0, proc.stderr
    trials = _trials(storage, "bad")
    pruned = [t for t in trials if t.state == TrialState.PRUNED]
    assert pruned, "no trial was pruned on a deliberately bad space"
    full = 2 * 8
    assert all(len(t.intermediate_values) < full for t in pruned)  # stopped before the end
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    for t in pruned:
        # The median rule: stopped where its running area fell below the others' median.
        step = max(t.intermediate_values)
        others = [c.intermediate_values[step] for c in complete]
        assert t.intermediate_values[step] < float(np.median(others))
    # Control: the same study without a pruner prunes nothing.
    proc = run_cli(tune_cmd(storage, "bad-nopruner", *base, "--pruner", "none"))
    assert proc.returncode == 0, proc.stderr
    assert not [t for t in _trials(storage, "bad-nopruner") if t.state == TrialState.PRUNED]


def test_hyperband_option_prunes_too(storage: Path, tmp_path: Path) -> None:
    space = tmp_path / "bad.toml"
    space.write_text("[agent.lr]\nlow = 1e-4\nhigh = 1.0\nlog = true\n")
    proc = run_cli(
        tune_cmd(
            storage,
            "hb",
            "--trials",
            "16",
            "--maps",
            "map1,map2",
            "--epochs",
            "8",
            "--seeds",
            "0-1",
            "--space",
            str(space),
            "--pruner",
            "hyperband",
        )
    )
    assert proc.returncode == 0, proc.stderr
    assert any(t.state == TrialState.PRUNED for t in _trials(storage, "hb"))


def test_resume_with_another_objective_is_refused(storage: Path) -> None:
    base = ["--trials", "2", "--maps", "map1", "--epochs", "3", "--seeds", "0"]
    assert run_cli(tune_cmd(storage, "sig", *base)).returncode == 0
    other = run_cli(tune_cmd(storage, "sig", "--trials", "2", "--maps", "map1", "--epochs", "3", "--seeds", "0-1"))
    assert other.returncode == 2
    assert "--seeds" in other.stderr and len(other.stderr.strip().splitlines()) == 1


def test_seeded_tpe_is_reproducible(storage: Path) -> None:
    base = ["--trials", "12", "--maps", "map1", "--epochs", "4", "--seeds", "0", "--sampler-seed", "7"]
    for name in ("a", "b"):
        assert run_cli(tune_cmd(storage, name, *base)).returncode == 0
    assert run_cli(tune_cmd(storage, "c", *base[:-1], "8")).returncode == 0
    a, b, c = ([t.params for t in _trials(storage, n)] for n in ("a", "b", "c"))
    assert a == b  # TPE past its random startup trials too (12 trials, 4 startup)
    assert a != c


def test_resume_in_the_startup_phase_repeats_no_trial(storage: Path) -> None:
    # A study of 30 trials has 10 random startup trials; each "run" here is a fresh
    # process's sampler (the same seed) that does 3 trials and stops, as an interrupted
    # `perdpp tune` and its rerun do.
    from perdpp.bench.tune.space import build_space
    from perdpp.bench.tune.spec import TuneSpec
    from perdpp.bench.tune.worker import make_sampler

    from tune_synthetic import KEYS

    space = build_space(KEYS)
    spec = TuneSpec(
        study="startup",
        storage=str(storage),
        agent="pded",
        maps=("map1",),
        seeds=(0,),
        trials=30,
        epochs=2,
        space=space,
    )

    def params(name: str, runs: int, per_run: int, worker: int = 0) -> list[tuple]:
        optuna.create_study(storage=open_storage(str(storage)), study_name=name, direction="maximize")
        for _ in range(runs):
            study = optuna.load_study(
                study_name=name, storage=open_storage(str(storage)), sampler=make_sampler(spec, worker)
            )
            study.optimize(lambda t: sum(float(v) for v in space.suggest(t).values()), n_trials=per_run)
        return [tuple(sorted(t.params.items())) for t in _trials(storage, name)]

    resumed = params("resumed", 3, 3)
    assert len(set(resumed)) == 9, "a resumed study repeated a finished trial"
    # Startup draws follow the trial number, not the process: one uninterrupted run draws the same.
    assert params("once", 1, 9) == resumed
    assert params("other-worker", 1, 9, worker=1) == resumed


def test_one_worker_killed_alone_leaves_no_trial_running(storage: Path) -> None:
    # Worker 1 SIGKILLs itself in its second trial; worker 0 goes on, and the command
    # fails and re-queues that trial as soon as it sees the death.
    cmd = tune_cmd(
        storage,
        "alone",
        "--workers",
        "2",
        "--trials",
        "10",
        "--maps",
        "map1",
        "--epochs",
        "4",
        "--seeds",
        "0",
        "--pruner",
        "none",
    )
    proc = run_cli(cmd, env={"PERDPP_TEST_DIE_AFTER_TRIALS": "1@1", "PERDPP_TEST_SYNTH_SLEEP": "0.05"})
    info = summary(proc)
    assert info["worker_exits"] == [0, -9]
    assert proc.returncode == 0, proc.stderr
    trials = _trials(storage, "alone")
    assert not [t for t in trials if t.state == TrialState.RUNNING]
    [killed] = [t for t in trials if t.state == TrialState.FAIL]
    [retry] = [t for t in trials if t.user_attrs.get("retry_of") == killed.number]
    assert info["recovered_failed"] == [killed.number]
    # Retried by worker 0, unless it had already finished the study when the death was seen.
    assert retry.state in (TrialState.COMPLETE, TrialState.WAITING)
    if retry.state == TrialState.COMPLETE:
        assert retry.params == killed.params
