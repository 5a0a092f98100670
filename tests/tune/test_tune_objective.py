"""The objective: normalised AUC over maps and seeds, and the running value the pruner sees."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
import optuna
import pytest

from perdpp.bench.tune.objective import Objective, auc
from perdpp.bench.tune.space import build_space
from perdpp.bench.tune.trainer import TrainOutcome

from tune_synthetic import KEYS, Trainer

if TYPE_CHECKING:
    from perdpp.agents.loop import EpochHook


def test_auc_is_the_mean_success_rate_over_epochs() -> None:
    s = np.array([[0.0, 0.5, 1.0, 1.0], [0.0, 0.0, 0.0, 0.4]])
    assert auc(s) == pytest.approx([0.625, 0.1])
    with pytest.raises(ValueError):
        auc(np.zeros((2, 0)))


class _Fixed:
    """Trainer returning given curves per map; ``hook`` chooses whether it reports per epoch."""

    def __init__(self, curves: Mapping[str, np.ndarray], hook: bool) -> None:
        self.curves, self.hook, self.calls = curves, hook, 0

    def key_types(self) -> Mapping[str, str]:
        return KEYS

    def check(self, agent: str, overrides: Mapping[str, object]) -> None:
        pass

    def epochs(self, agent: str, overrides: Mapping[str, object]) -> int:
        return 4

    def train(
        self, agent: str, overrides: Mapping[str, object], seeds: Sequence[int], on_epoch: EpochHook
    ) -> TrainOutcome:
        self.calls += 1
        c = self.curves[str(overrides["env.map"])]
        if self.hook:
            for e in range(c.shape[1]):
                on_epoch(e, c[:, e])
        return TrainOutcome(c, c[:, -2:].mean(axis=1))


CURVES = {
    "m1": np.array([[0.0, 0.5, 1.0, 1.0], [0.0, 0.0, 0.0, 0.4]]),
    "m2": np.array([[0.2, 0.2, 0.2, 0.2], [1.0, 1.0, 1.0, 1.0]]),
}


@pytest.mark.parametrize("hook", [True, False])
def test_objective_value_reports_and_user_attrs(hook: bool) -> None:
    trainer = _Fixed(CURVES, hook)
    obj = Objective(
        trainer=trainer,
        agent="pded",
        maps=["m1", "m2"],
        seeds=[0, 1],
        space=build_space(KEYS),
        epochs=4,
        fixed={"agent.gamma": 0.9},
    )
    study = optuna.create_study(direction="maximize", pruner=optuna.pruners.NopPruner())
    study.optimize(obj, n_trials=1)
    t = study.trials[0]
    expected = np.mean([auc(CURVES["m1"]).mean(), auc(CURVES["m2"]).mean()])
    assert t.value == pytest.approx(expected)
    assert t.user_attrs["auc_by_map"] == pytest.approx({"m1": 0.3625, "m2": 0.6})
    assert t.user_attrs["final_success"] == pytest.approx(np.mean([np.mean([1.0, 0.2]), np.mean([0.2, 1.0])]))
    steps = sorted(t.intermediate_values)
    assert steps == list(range(8))  # one report per epoch, counted across maps
    values = [t.intermediate_values[s] for s in steps]
    assert values == sorted(values)  # the running area only grows
    assert values[-1] == pytest.approx(expected)  # ... and ends at the objective
    assert values[3] == pytest.approx(CURVES["m1"].mean(axis=0).sum() / 8)


def test_overrides_lay_params_over_fixed_with_map_and_epochs() -> None:
    obj = Objective(
        trainer=Trainer(),
        agent="pded",
        maps=["map1"],
        seeds=[0],
        space=build_space(KEYS),
        epochs=7,
        fixed={"agent.gamma": 0.9, "sampler.alpha": 0.1},
    )
    ov = obj.overrides({"sampler.alpha": 0.5}, "map2")
    assert ov == {"agent.gamma": 0.9, "sampler.alpha": 0.5, "env.map": "map2", "train.epochs": 7}


class _AlwaysPrune(optuna.pruners.BasePruner):
    def prune(self, study: optuna.Study, trial: optuna.trial.FrozenTrial) -> bool:
        return True


@pytest.mark.parametrize("hook, reports", [(True, 1), (False, 4)])
def test_pruning_granularity_follows_the_trainer_hook(hook: bool, reports: int) -> None:
    # With a per-epoch hook a trial stops after its first epoch; without, after its first map.
    trainer = _Fixed(CURVES, hook)
    obj = Objective(trainer=trainer, agent="pded", maps=["m1", "m2"], seeds=[0, 1], space=build_space(KEYS), epochs=4)
    study = optuna.create_study(direction="maximize", pruner=_AlwaysPrune())
    study.optimize(obj, n_trials=1)
    t = study.trials[0]
    assert t.state == optuna.trial.TrialState.PRUNED
    assert len(t.intermediate_values) == reports
    assert trainer.calls == 1
