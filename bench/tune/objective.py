"""The tuning objective: area under the success-rate curve, averaged over maps and seeds.

For one run (a map and a seed) trained for E epochs with per-epoch success rates
``s_0 .. s_{E-1}`` (each in [0, 1]), the area under the curve, normalised by the
number of epochs, is::

    auc = (1 / E) * sum_e s_e

i.e. the area under the step curve with unit-width epochs divided by E, so it lies in
[0, 1] and equals the mean success rate over training. It rewards learning *fast* as
well as learning *well*, which the final convergence success alone does not (two
configurations can converge to the same rate 40 epochs apart). The objective
(maximised) is the mean of ``auc`` over every map and seed. The paper's final
convergence success (mean of the last epochs) is recorded beside it as the user
attribute ``final_success``, with per-map values in ``auc_by_map`` and
``final_success_by_map``.

Pruning: maps are trained one after another in the order given, so step ``t`` of a
trial is its ``t``-th epoch counting across maps (``t = m * E + e``). The value
reported at step ``t`` is the area accumulated so far over the same denominator::

    running_t = (sum over finished epochs of the mean-over-seeds success) / (n_maps * E)

It only grows, it ends at exactly the objective, and every trial of a study passes
the same steps in the same order, so comparing trials at equal ``t`` (as the median
and Hyperband pruners do) compares like with like.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import optuna

from perdpp.bench.tune.owner import worker_identity
from perdpp.bench.tune.space import Space
from perdpp.bench.tune.trainer import Trainer


def auc(success: np.ndarray) -> np.ndarray:
    """Normalised area under each success-rate curve: ``success`` ``(S, E)`` -> ``(S,)`` in [0, 1]."""
    success = np.asarray(success, dtype=np.float64)
    if success.ndim != 2 or success.shape[1] == 0:
        raise ValueError(f"success curves must have shape (seeds, epochs >= 1), got {success.shape}")
    return success.mean(axis=1)


@dataclass
class Objective:
    """Callable Optuna objective for one study.

    ``fixed`` holds the ``--set`` overrides; the trial's parameters are laid over them
    with ``env.map`` and ``train.epochs`` (``epochs``, per map). ``die_after`` is the test
    hook ``PERDPP_TEST_DIE_AFTER_TRIALS``: this process kills itself with SIGKILL once its
    ``die_after + 1``-th trial has reported its first epoch, leaving a RUNNING trial behind
    exactly as a crash would.
    """

    trainer: Trainer
    agent: str
    maps: Sequence[str]
    seeds: Sequence[int]
    space: Space
    epochs: int
    fixed: Mapping[str, object] = field(default_factory=dict)
    die_after: int | None = None
    _started: int = 0

    def overrides(self, params: Mapping[str, object], map_name: str) -> dict[str, object]:
        """The configuration overrides of one trial on one map."""
        out: dict[str, object] = dict(self.fixed)
        out.update(params)
        out["env.map"] = map_name
        out["train.epochs"] = self.epochs
        return out

    def __call__(self, trial: optuna.Trial) -> float:
        # Owner first: if this process dies from here on, a resumed run can tell the
        # trial's worker is gone and retry it.
        trial.set_user_attr("worker", worker_identity())
        self._started += 1
        params = self.space.suggest(trial)
        run = _RunningArea(trial, len(self.maps), self.epochs, self._maybe_die)
        aucs: dict[str, float] = {}
        finals: dict[str, float] = {}
        for m, map_name in enumerate(self.maps):
            run.start_map(m)
            outcome = self.trainer.train(self.agent, self.overrides(params, map_name), self.seeds, run.on_epoch)
            success = np.asarray(outcome.success, dtype=np.float64)
            if success.shape != (len(self.seeds), self.epochs):
                raise RuntimeError(
                    f"trainer returned curves of shape {success.shape} for "
                    f"{len(self.seeds)} seeds x {self.epochs} epochs"
                )
            # Epochs the trainer did not report as they happened are reported now, so
            # the pruner sees the whole map at once (coarser, still correct).
            run.finish_map(success, last=m == len(self.maps) - 1)
            aucs[map_name] = float(auc(success).mean())
            finals[map_name] = float(np.mean(outcome.final_success))
        trial.set_user_attr("auc_by_map", aucs)
        trial.set_user_attr("final_success_by_map", finals)
        trial.set_user_attr("final_success", float(np.mean(list(finals.values()))))
        return float(np.mean(list(aucs.values())))

    def _maybe_die(self) -> None:
        if self.die_after is not None and self._started > self.die_after:
            os.kill(os.getpid(), signal.SIGKILL)


class _RunningArea:
    """Reports ``running_t`` (see the module docstring) step by step and asks the pruner."""

    def __init__(self, trial: optuna.Trial, n_maps: int, epochs: int, after_report: Callable[[], None]) -> None:
        self.trial = trial
        self.n_maps = n_maps
        self.denominator = float(n_maps * epochs)
        self.epochs = epochs
        self.after_report = after_report
        self.area = 0.0
        self.map = 0
        self.done = 0  # epochs of the current map reported so far

    def start_map(self, m: int) -> None:
        self.map, self.done = m, 0

    def on_epoch(self, epoch: int, rates: np.ndarray) -> None:
        """The trainer's per-epoch hook: report, then prune (raises ``optuna.TrialPruned``)."""
        self._report(epoch, rates)
        final_step = self.map == self.n_maps - 1 and epoch == self.epochs - 1
        if not final_step and self.trial.should_prune():
            raise optuna.TrialPruned(f"pruned at map {self.map} epoch {epoch}")

    def finish_map(self, success: np.ndarray, last: bool) -> None:
        """Report the epochs the trainer did not, then give the pruner its say (not after the last map:
        a finished trial is worth keeping)."""
        for epoch in range(self.done, success.shape[1]):
            self._report(epoch, success[:, epoch])
        if not last and self.trial.should_prune():
            raise optuna.TrialPruned(f"pruned after map {self.map}")

    def _report(self, epoch: int, rates: np.ndarray) -> None:
        if epoch != self.done or epoch >= self.epochs:
            raise RuntimeError(f"trainer reported epoch {epoch} where epoch {self.done} was due")
        self.area += float(np.mean(rates))
        self.done += 1
        self.trial.report(self.area / self.denominator, self.map * self.epochs + epoch)
        self.after_report()
