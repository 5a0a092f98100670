"""The pruner's warm-up and startup settings (``--pruner-warmup``, ``--pruner-startup``)."""

from __future__ import annotations

import optuna

from perdpp.bench.tune.report import _pruner_text
from perdpp.bench.tune.space import build_space
from perdpp.bench.tune.spec import TuneSpec
from perdpp.bench.tune.worker import make_pruner

from tune_synthetic import KEYS


def _spec(**kw: object) -> TuneSpec:
    return TuneSpec(
        study="s",
        storage="x.log",
        agent="pded",
        maps=("map1", "map2"),
        seeds=(0,),
        trials=4,
        epochs=10,
        space=build_space(KEYS, (), {}),
        **kw,
    )


def test_defaults_keep_the_earlier_pruners() -> None:
    median = make_pruner(_spec())
    assert isinstance(median, optuna.pruners.MedianPruner)
    assert median._n_startup_trials == 5 and median._n_warmup_steps == 5  # half of one map's 10 epochs
    hyper = make_pruner(_spec(pruner="hyperband"))
    assert hyper._min_resource == 2 and hyper._max_resource == 20


def test_warmup_and_startup_reach_the_pruner() -> None:
    median = make_pruner(_spec(pruner_warmup=12, pruner_startup=8))
    assert median._n_startup_trials == 8 and median._n_warmup_steps == 12  # into the second map
    assert make_pruner(_spec(pruner="hyperband", pruner_warmup=7))._min_resource == 7


def test_report_names_the_settings_given() -> None:
    assert _pruner_text({"pruner": "median", "pruner_warmup": None, "pruner_startup": 5}) == "median"
    assert (
        _pruner_text({"pruner": "median", "pruner_warmup": 12, "pruner_startup": 8}) == "median (warm-up 12, startup 8)"
    )
    assert _pruner_text({"pruner": "hyperband"}) == "hyperband"
