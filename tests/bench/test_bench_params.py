"""``perdpp bench --params best:STUDY``: a tuning study's best parameters under the grid."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest

from perdpp.bench.cli import build_parser, main
from perdpp.bench.commands.bench import experiment_from_args


def _study(path: Path) -> str:
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
    study = optuna.create_study(study_name="s1", storage=storage, direction="maximize")
    for alpha, value in [(0.2, 0.1), (0.8, 0.9), (0.5, 0.4)]:
        study.enqueue_trial({"sampler.alpha": alpha, "sampler.candidate_multiple": 3})
        study.optimize(
            lambda t: (
                value
                if t.suggest_float("sampler.alpha", 0, 1) >= 0 and t.suggest_int("sampler.candidate_multiple", 1, 16)
                else 0.0
            ),
            n_trials=1,
        )
    return str(path)


def test_params_best_lays_the_best_trial_under_the_grid(tmp_path: Path) -> None:
    log = _study(tmp_path / "tune.log")
    args = build_parser("bench").parse_args(
        [
            "bench",
            "--runs",
            "pded",
            "--maps",
            "map1",
            "--seeds",
            "0",
            "--params",
            "best:s1",
            "--tune-storage",
            log,
            "--set",
            "sampler.candidate_multiple=5",
        ]
    )
    exp = experiment_from_args(args)
    cfg = exp.cells[0].config
    assert cfg["sampler.alpha"] == pytest.approx(0.8)  # the best trial's value
    assert cfg["sampler.candidate_multiple"] == 5  # --set wins over the study
    assert exp.name == "adhoc-best-s1"


@pytest.mark.parametrize("params, needle", [("best:nope", "no study 'nope'"), ("worst:s1", "expected best:STUDY")])
def test_params_mistakes_exit_2(tmp_path: Path, capsys, params: str, needle: str) -> None:
    log = _study(tmp_path / "tune.log")
    store = tmp_path / "s.db"
    code = main(
        [
            "bench",
            "--runs",
            "dqn",
            "--maps",
            "map1",
            "--params",
            params,
            "--tune-storage",
            log,
            "--store",
            str(store),
            "--dry-run",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1
    assert not store.exists()
