"""``perdpp tune-report`` and ``best_params`` on a small synthetic study."""

from __future__ import annotations

from pathlib import Path

import optuna
from optuna.trial import TrialState

from perdpp.bench.tune import best_params
from perdpp.bench.tune.storage import open_storage

from tune_helpers import run_cli, tune_cmd


def test_report_and_best_params(storage: Path, tmp_path: Path) -> None:
    proc = run_cli(
        tune_cmd(
            storage, "rep", "--trials", "8", "--maps", "map1,map2", "--epochs", "4", "--seeds", "0-1", "--extra", "lr"
        )
    )
    assert proc.returncode == 0, proc.stderr
    study = optuna.load_study(study_name="rep", storage=open_storage(str(storage)))
    best = max(study.get_trials(states=(TrialState.COMPLETE,)), key=lambda t: t.value)
    params = best_params("rep", str(storage))
    assert params == best.params
    assert set(params) == {"sampler.candidate_multiple", "sampler.alpha", "sampler.beta0", "agent.lr"}

    out = tmp_path / "lb"
    rep = run_cli(["tune-report", "--study", "rep", "--storage", str(storage), "--out", str(out), "--top", "3"])
    assert rep.returncode == 0, rep.stderr
    page = (out / "tuning.md").read_text()
    for heading in (
        "# Tuning: study `rep`",
        "## Best parameters",
        "## Top 3 trials",
        "## Parameter importances",
        "## Figures",
    ):
        assert heading in page
    assert f"objective **{best.value:.4f}**" in page
    assert "| `agent.lr` |" in page and "float log 0.0001..0.003" in page
    assert page.count("\n| ") >= 3 + 4  # top-trial rows and best-parameter rows
    for png in ("tuning_history.png", "tuning_parallel.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
        assert f"]({png})" in page


def test_report_of_unknown_study_exits_2(storage: Path, tmp_path: Path) -> None:
    assert (
        run_cli(tune_cmd(storage, "one", "--trials", "1", "--maps", "map1", "--epochs", "2", "--seeds", "0")).returncode
        == 0
    )
    rep = run_cli(["tune-report", "--study", "two", "--storage", str(storage), "--out", str(tmp_path)])
    assert rep.returncode == 2 and "no study 'two'" in rep.stderr and "studies there: one" in rep.stderr
    rep = run_cli(["tune-report", "--study", "one", "--storage", str(tmp_path / "missing.log")])
    assert rep.returncode == 2 and "no tuning storage" in rep.stderr
    assert not (tmp_path / "missing.log").exists()


def test_a_trial_without_a_finite_objective_is_never_best(storage: Path, tmp_path: Path) -> None:
    """A journal whose complete trials include a NaN objective (damaged or edited): ``best_params`` and the
    report rank only the finite ones, and the report says which were left out."""
    from optuna.distributions import FloatDistribution
    from optuna.trial import create_trial

    study = optuna.create_study(study_name="nan", storage=open_storage(str(storage)), direction="maximize")
    dist = {"sampler.alpha": FloatDistribution(0.0, 1.0)}
    for value, alpha in ((0.875, 0.9), (0.25, 0.4), (0.125, 0.6)):
        study.add_trial(
            create_trial(state=TrialState.COMPLETE, value=value, params={"sampler.alpha": alpha}, distributions=dist)
        )
    text = storage.read_text()
    assert text.count("0.875") == 1
    storage.write_text(text.replace("0.875", "NaN"))  # optuna refuses to write one; an edited journal holds it
    assert best_params("nan", str(storage)) == {"sampler.alpha": 0.4}
    rep = run_cli(["tune-report", "--study", "nan", "--storage", str(storage), "--out", str(tmp_path / "lb")])
    assert rep.returncode == 0, rep.stderr
    page = (tmp_path / "lb" / "tuning.md").read_text()
    assert "objective **0.2500**" in page and "left out of every ranking" in page and "(trial 0)" in page
