"""One tuning worker: ask, train, tell, until the study holds the requested number of trials.

``--trials`` is the study's total. A worker counts finished trials (COMPLETE and
PRUNED) in the storage *before* asking for a new one, so the study never ends short
and overshoots only when several workers pass the check at the same moment: at most
``workers - 1`` extra trials (per machine, with an RDB storage shared by several).
FAILED trials do not count; their parameters are retried (``bench.tune.recovery``).
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import sys
import threading
import zlib
from collections.abc import Callable, Iterator, Sequence

import numpy as np
import optuna
from optuna.trial import FrozenTrial, TrialState

from perdpp.bench.tune.objective import Objective
from perdpp.bench.tune.spec import TuneSpec
from perdpp.bench.tune.storage import kind, open_storage
from perdpp.bench.tune.trainer import Trainer, load_trainer

DIE_AFTER_ENV = "PERDPP_TEST_DIE_AFTER_TRIALS"
FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)


def finished(study: optuna.Study) -> int:
    """Trials that count toward ``--trials``."""
    return len(study.get_trials(deepcopy=False, states=FINISHED))


def sampler_seed(spec: TuneSpec, index: int) -> int:
    """Worker ``index``'s TPE seed (past the startup phase): distinct per worker, so that two
    workers asking at the same moment with the same history do not draw the same candidates.

    With an RDB storage the host name is mixed in too, because every machine runs the
    same command (and so the same worker indices). On a journal file the seeds depend
    only on ``--sampler-seed`` and the index, so a one-worker study is reproducible.
    Startup trials do not use it (``TrialSeededTPE``).
    """
    parts = [spec.sampler_seed, index]
    if kind(spec.storage) == "rdb":
        parts.append(zlib.crc32(socket.gethostname().encode()))
    return int(np.random.SeedSequence(parts).generate_state(1)[0])


class TrialSeededTPE(optuna.samplers.BaseSampler):
    """TPE whose random startup trials draw from a seed derived from the trial number.

    Optuna's TPE draws its startup trials from one generator seeded once per process, so
    a study resumed in its startup phase would draw the trials it already ran again. Here
    trial ``n`` of the startup phase draws from ``SeedSequence([seed, n, crc32(name)])``:
    the same trial number gets the same values whoever runs it, and a resumed study
    continues with new ones. Past the startup phase, TPE proper decides (its candidates
    come from the study's history, so they do not repeat either).
    """

    def __init__(self, seed: int, tpe_seed: int, n_startup_trials: int) -> None:
        self._seed = seed
        self._n_startup_trials = n_startup_trials
        self._tpe = optuna.samplers.TPESampler(seed=tpe_seed, n_startup_trials=n_startup_trials)

    def _in_startup(self, study: optuna.Study) -> bool:
        # The count TPE itself uses to leave its startup phase.
        return len(study.get_trials(deepcopy=False, states=FINISHED)) < self._n_startup_trials

    def infer_relative_search_space(self, study: optuna.Study, trial: FrozenTrial) -> dict:
        return self._tpe.infer_relative_search_space(study, trial)

    def sample_relative(self, study: optuna.Study, trial: FrozenTrial, search_space: dict) -> dict:
        return self._tpe.sample_relative(study, trial, search_space)

    def sample_independent(
        self,
        study: optuna.Study,
        trial: FrozenTrial,
        param_name: str,
        param_distribution: optuna.distributions.BaseDistribution,
    ) -> object:
        if self._in_startup(study):
            seed = np.random.SeedSequence([self._seed, trial.number, zlib.crc32(param_name.encode())])
            draw = optuna.samplers.RandomSampler(seed=int(seed.generate_state(1)[0]))
            return draw.sample_independent(study, trial, param_name, param_distribution)
        return self._tpe.sample_independent(study, trial, param_name, param_distribution)

    def before_trial(self, study: optuna.Study, trial: FrozenTrial) -> None:
        self._tpe.before_trial(study, trial)

    def after_trial(
        self, study: optuna.Study, trial: FrozenTrial, state: TrialState, values: Sequence[float] | None
    ) -> None:
        self._tpe.after_trial(study, trial, state, values)

    def reseed_rng(self) -> None:
        self._tpe.reseed_rng()


def make_sampler(spec: TuneSpec, index: int) -> optuna.samplers.BaseSampler:
    """Seeded TPE (``TrialSeededTPE``); random startup trials are a third of a small study, at most 10."""
    return TrialSeededTPE(
        seed=spec.sampler_seed, tpe_seed=sampler_seed(spec, index), n_startup_trials=min(10, max(2, spec.trials // 3))
    )


def make_pruner(spec: TuneSpec) -> optuna.pruners.BasePruner:
    """MedianPruner (default), Hyperband, or none.

    Steps are epochs counted across maps (``bench.tune.objective``). By default the
    median pruner waits for 5 finished trials (``pruner_startup``) and half of the first
    map (``pruner_warmup`` epochs) before it judges; Hyperband's smallest budget is a
    quarter of a map (or ``pruner_warmup`` epochs) and its largest the whole trial.
    """
    total = len(spec.maps) * spec.epochs
    if spec.pruner == "median":
        warmup = spec.epochs // 2 if spec.pruner_warmup is None else spec.pruner_warmup
        return optuna.pruners.MedianPruner(n_startup_trials=spec.pruner_startup, n_warmup_steps=warmup)
    if spec.pruner == "hyperband":
        smallest = max(1, spec.epochs // 4) if spec.pruner_warmup is None else spec.pruner_warmup
        return optuna.pruners.HyperbandPruner(min_resource=smallest, max_resource=total, reduction_factor=3)
    if spec.pruner == "none":
        return optuna.pruners.NopPruner()
    raise ValueError(f"--pruner: unknown pruner {spec.pruner!r} (valid: median, hyperband, none)")


def load(spec: TuneSpec, index: int = 0) -> optuna.Study:
    """The study, opened with this worker's sampler and the spec's pruner."""
    return optuna.load_study(
        study_name=spec.study,
        storage=open_storage(spec.storage, spec.workers),
        sampler=make_sampler(spec, index),
        pruner=make_pruner(spec),
    )


def _die_after(index: int) -> int | None:
    """The test hook: ``N`` (every worker dies in its trial N + 1) or ``N@I`` (only worker ``I``)."""
    raw = os.environ.get(DIE_AFTER_ENV) or ""
    count, _, who = raw.partition("@")
    if not count or (who and int(who) != index):
        return None
    return int(count)


def _printer(spec: TuneSpec, index: int) -> Callable[[optuna.Study, FrozenTrial], None]:
    """A callback printing one line per finished trial on stderr (unless ``--quiet``)."""

    def report(study: optuna.Study, trial: FrozenTrial) -> None:
        if spec.quiet:
            return
        value = "" if trial.value is None else f" {trial.value:.4f}"
        params = " ".join(f"{k}={_fmt(v)}" for k, v in trial.params.items())
        print(
            f"tune: trial {trial.number} {trial.state.name.lower()}{value} "
            f"[{finished(study)}/{spec.trials}, worker {index}] {params}",
            file=sys.stderr,
            flush=True,
        )

    return report


def _fmt(v: object) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def run_worker(spec: TuneSpec, index: int = 0, trainer: Trainer | None = None) -> int:
    """Run trials until the study has ``spec.trials`` finished ones; returns how many this worker ran."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    trainer = trainer if trainer is not None else load_trainer(spec.trainer)
    study = load(spec, index)
    objective = Objective(
        trainer=trainer,
        agent=spec.agent,
        maps=spec.maps,
        seeds=spec.seeds,
        space=spec.space,
        epochs=spec.epochs,
        fixed=spec.fixed_dict,
        die_after=_die_after(index),
    )
    printer = _printer(spec, index)
    ran = 0
    with _quiet_interrupt():
        while finished(study) < spec.trials:
            study.optimize(objective, n_trials=1, callbacks=[printer])
            ran += 1
    return ran


@contextlib.contextmanager
def _quiet_interrupt() -> Iterator[None]:
    """Ctrl-C in the main thread: quiet Optuna (it would log the stopped trial with a
    traceback) before ``KeyboardInterrupt`` unwinds; the command prints one line."""
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield  # a worker process (its parent handles Ctrl-C) or a caller with its own handler
        return

    def handler(signum: int, frame: object) -> None:
        optuna.logging.set_verbosity(optuna.logging.ERROR)
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
