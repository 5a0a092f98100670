"""Running a study: create or resume it, recover lost trials, start the workers, sum up.

``run_tune(spec)`` is what ``perdpp tune`` calls. Running the same command again
resumes: the study is loaded (its objective must match, see ``TuneSpec.signature``),
trials lost to dead workers are retried, and the workers run until the study holds
``spec.trials`` finished trials. ``best_params`` reads a study's best parameters for
``perdpp bench --params best:NAME``.
"""

from __future__ import annotations

import math
import os
import pickle
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import optuna
from optuna.trial import FrozenTrial, TrialState

from perdpp.bench.executors.lifecycle import stop_children
from perdpp.bench.tune.objective import Objective
from perdpp.bench.tune.recovery import Recovery, recover
from perdpp.bench.tune.spec import TuneSpec, signature_mismatch
from perdpp.bench.tune.storage import DEFAULT_STORAGE, kind, open_storage
from perdpp.bench.tune.trainer import Trainer, load_trainer
from perdpp.bench.tune.worker import finished, make_pruner, make_sampler, run_worker

ATTR = "perdpp"  # study user attribute holding the objective's signature
RUN_ATTR = "perdpp_run"  # the latest run's pruner, sampler seed, workers and trial target


@dataclass
class TuneResult:
    """The state of a study after a ``run_tune``."""

    study: str
    complete: int
    pruned: int
    failed: int
    running: int
    best_value: float | None
    best_params: dict[str, object]
    recovery: Recovery
    worker_exits: list[int] = field(default_factory=list)

    @property
    def finished(self) -> int:
        """Complete plus pruned: what ``--trials`` counts."""
        return self.complete + self.pruned


def check_config(spec: TuneSpec, trainer: Trainer) -> None:
    """Fail early (``ValueError``, one line) on a configuration no trial could train.

    Every map is checked with each parameter at the middle of its range, and each
    parameter's range ends (or every choice) are checked with the others at their
    middles, so a range reaching outside what the configuration accepts (say, beta0 up
    to 2) is refused here rather than as failed trials later.
    """
    objective = Objective(
        trainer=trainer,
        agent=spec.agent,
        maps=spec.maps,
        seeds=spec.seeds,
        space=spec.space,
        epochs=spec.epochs,
        fixed=spec.fixed_dict,
    )
    mid = spec.space.midpoint()
    for map_name in spec.maps:
        trainer.check(spec.agent, objective.overrides(mid, map_name))
    for p in spec.space.params:
        ends = p.choices if p.kind == "categorical" else (p.low, p.high)
        for value in ends:
            trainer.check(spec.agent, objective.overrides({**mid, p.key: value}, spec.maps[0]))


def open_study(spec: TuneSpec) -> optuna.Study:
    """Create the study, or load it and check it tunes the same objective."""
    storage = open_storage(spec.storage, spec.workers, repair=True)
    current = spec.signature()
    names = {s.study_name for s in optuna.get_all_study_summaries(storage, include_best_trial=False)}
    if spec.study in names:
        # Checked before anything is written: a refused run leaves the storage as it was
        # (``create_study(load_if_exists=True)`` appends a record even for a study that exists).
        study = optuna.load_study(
            study_name=spec.study, storage=storage, sampler=make_sampler(spec, 0), pruner=make_pruner(spec)
        )
        stored = study.user_attrs.get(ATTR)
        if stored is not None:
            diff = signature_mismatch(stored, current)
            if diff is not None:
                raise ValueError(
                    f"study {spec.study!r} tunes another objective: {diff}; "
                    f"rerun with the study's options or pick another --study"
                )
    else:
        study = optuna.create_study(
            storage=storage,
            study_name=spec.study,
            direction="maximize",
            sampler=make_sampler(spec, 0),
            pruner=make_pruner(spec),
        )
    if study.user_attrs.get(ATTR) is None:
        study.set_user_attr(ATTR, current)
    return study


def _spawn(spec: TuneSpec, on_death: Callable[[], None]) -> list[int]:
    """Start ``spec.workers`` worker processes (``bench.tune.child``) and wait; returns their exit codes.

    Fresh interpreters rather than fork: forking after torch or a storage connection is
    open is unsafe, and multiprocessing's spawn would re-run the CLI's ``__main__``.
    Each worker dies with this process (``die_with_parent``). When one exits abnormally
    while others still run, ``on_death`` fails and re-queues its trial at once, so a
    surviving worker retries it instead of leaving it RUNNING.
    """
    threads = max(1, (os.cpu_count() or 1) // spec.workers)
    env = dict(os.environ)
    # One BLAS/OpenMP pool per worker, sized so the workers share the cores.
    env.setdefault("OMP_NUM_THREADS", str(threads))
    env.setdefault("MKL_NUM_THREADS", str(threads))
    procs = []
    try:
        for i in range(spec.workers):
            proc = subprocess.Popen([sys.executable, "-m", "perdpp.bench.tune.child"], stdin=subprocess.PIPE, env=env)
            procs.append(proc)
            assert proc.stdin is not None
            proc.stdin.write(pickle.dumps((spec, i, os.getpid())))
            proc.stdin.close()
        seen: set[int] = set()
        while True:
            codes = [p.poll() for p in procs]
            if None not in codes:
                break
            dead = [i for i, c in enumerate(codes) if c not in (None, 0) and i not in seen]
            if dead:
                seen.update(dead)
                on_death()
            time.sleep(0.2)
        return [p.returncode for p in procs]
    except KeyboardInterrupt:
        # The workers ignore the terminal's Ctrl-C; stopping them here (SIGTERM) lets
        # Optuna mark their trials FAIL quietly, and a rerun retries them.
        stop_children(procs)
        raise


@dataclass
class Prepared:
    """A study opened and checked, with lost trials already re-queued."""

    study: optuna.Study
    recovery: Recovery
    trainer: Trainer


def prepare(spec: TuneSpec, trainer: Trainer | None = None) -> Prepared:
    """Everything that can fail because of the user, before any trial runs.

    ``ValueError`` (one line) on bad counts, a configuration no trial could train, a
    storage that cannot be opened, or a study that tunes another objective. Then the
    study is created or loaded and ``bench.tune.recovery.recover`` retries lost trials.
    """
    if spec.trials < 1:
        raise ValueError(f"--trials: must be at least 1, got {spec.trials}")
    if spec.workers < 1:
        raise ValueError(f"--workers: must be at least 1, got {spec.workers}")
    if spec.epochs < 1:
        raise ValueError(f"--epochs: must be at least 1, got {spec.epochs}")
    total = len(spec.maps) * spec.epochs
    if spec.pruner_warmup is not None:
        if spec.pruner == "none":
            raise ValueError("--pruner-warmup: there is no pruner (--pruner none)")
        low = 0 if spec.pruner == "median" else 1
        if not low <= spec.pruner_warmup < total:
            raise ValueError(
                f"--pruner-warmup: must be in [{low}, {total - 1}] (epochs over all maps of a trial), "
                f"got {spec.pruner_warmup}"
            )
    if spec.pruner_startup != 5 and spec.pruner != "median":
        raise ValueError(f"--pruner-startup: only the median pruner has startup trials (--pruner {spec.pruner})")
    if spec.pruner_startup < 0:
        raise ValueError(f"--pruner-startup: must be at least 0, got {spec.pruner_startup}")
    trainer = trainer if trainer is not None else load_trainer(spec.trainer)
    check_config(spec, trainer)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = open_study(spec)
    study.set_user_attr(
        RUN_ATTR,
        {
            "pruner": spec.pruner,
            "pruner_warmup": spec.pruner_warmup,
            "pruner_startup": spec.pruner_startup,
            "sampler_seed": spec.sampler_seed,
            "workers": spec.workers,
            "trials": spec.trials,
        },
    )
    return Prepared(study, recover(study, spec.storage), trainer)


def execute(spec: TuneSpec, prepared: Prepared) -> TuneResult:
    """Run workers until the study holds ``spec.trials`` finished trials (one in-process worker
    when ``spec.workers == 1``, else that many processes)."""
    exits: list[int] = []
    if finished(prepared.study) < spec.trials:
        if spec.workers == 1:
            run_worker(spec, 0, prepared.trainer)
        else:

            def on_death() -> None:
                late = recover(prepared.study, spec.storage)
                prepared.recovery.failed += late.failed
                prepared.recovery.retried += late.retried

            exits = _spawn(spec, on_death)
            on_death()  # a worker that died last, or alone, leaves no RUNNING trial either
    return summarise(prepared.study, prepared.recovery, exits)


def run_tune(spec: TuneSpec, trainer: Trainer | None = None) -> TuneResult:
    """Create or resume the study and run it to ``spec.trials`` finished trials.

    ``trainer`` (in-process runs only, ``spec.workers == 1``) overrides ``spec.trainer``;
    spawned workers always import ``spec.trainer``.
    """
    return execute(spec, prepare(spec, trainer))


def scored(trials: Sequence[FrozenTrial]) -> tuple[list[FrozenTrial], list[FrozenTrial]]:
    """The complete trials whose objective is a finite number, and the complete ones whose is not (NaN, inf,
    not a number: a damaged or hand-edited journal). Only the first may be called best."""
    good, bad = [], []
    for t in trials:
        if t.state != TrialState.COMPLETE:
            continue
        v = t.value
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        (good if ok else bad).append(t)
    return good, bad


def summarise(study: optuna.Study, recovery: Recovery, exits: list[int]) -> TuneResult:
    """Counts by state and the best trial."""
    trials = study.get_trials(deepcopy=False)

    def count(state: TrialState) -> int:
        return sum(t.state == state for t in trials)

    complete, unscored = scored(trials)
    best = max(complete, key=lambda t: t.value) if complete else None  # type: ignore[arg-type, return-value]
    return TuneResult(
        study=study.study_name,
        complete=len(complete) + len(unscored),
        pruned=count(TrialState.PRUNED),
        failed=count(TrialState.FAIL),
        running=count(TrialState.RUNNING),
        best_value=None if best is None else best.value,
        best_params={} if best is None else dict(best.params),
        recovery=recovery,
        worker_exits=exits,
    )


def best_params(study_name: str, storage: str | None = None) -> dict[str, object]:
    """The best complete trial's parameters as ``{dotted config key: value}``.

    ``storage`` is the journal path or RDB URL the study was tuned in (default
    ``results/tune.log``). Only searched keys are returned; lay them over a config as
    ``--set`` overrides. ``ValueError`` (one line) if the study does not exist or has no
    complete trial.
    """
    study = load_existing(study_name, storage)
    complete, unscored = scored(study.get_trials(deepcopy=False))
    if not complete:
        extra = f" ({len(unscored)} complete with no finite objective)" if unscored else ""
        raise ValueError(f"study {study_name!r} has no complete trial with a finite objective yet{extra}")
    best = max(complete, key=lambda t: t.value)  # type: ignore[arg-type, return-value]
    return dict(best.params)


def load_existing(study_name: str, storage: str | None = None) -> optuna.Study:
    """Load a study that must already exist (``ValueError`` listing the storage's studies otherwise)."""
    target = storage or DEFAULT_STORAGE
    if kind(target) == "journal" and not os.path.exists(target):
        raise ValueError(f"no tuning storage at {target} (run perdpp tune first, or pass --storage)")
    st = open_storage(target)
    names = [s.study_name for s in optuna.get_all_study_summaries(st, include_best_trial=False)]
    if study_name not in names:
        listed = ", ".join(sorted(names)) or "none"
        raise ValueError(f"no study {study_name!r} in {target} (studies there: {listed})")
    return optuna.load_study(study_name=study_name, storage=st)
