"""``perdpp export``: rliable scores and our IQM CI against scipy's bootstrap; staging files of a killed export."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from perdpp.bench import stats
from perdpp.bench.cli import main
from perdpp.bench.executors.experiment import run_experiment
from perdpp.bench.grid import GridSpec, expand, merge_flags


def scored_runner(task, progress) -> list[dict]:
    """A known score per cell: agent index + seed/100 (no training)."""
    base = {"dqn": 0.1, "elastic": 0.5}[task.config["agent.name"]]
    return [
        {
            "seed": s,
            "map_digest": "x",
            "final_success": base + s / 100,
            "convergence_epoch": 2,
            "curve": [{"epoch": 1, "success_rate": 0.0}, {"epoch": 2, "success_rate": base}],
        }
        for s in task.seeds
    ]


@pytest.fixture
def store(tmp_path: Path) -> Path:
    spec = merge_flags(GridSpec(name="scored"), runs="dqn:uniform,elastic:uniform", maps="map1,map2", seeds="0-3")
    out = run_experiment(expand(spec), str(tmp_path / "s.db"), runner=scored_runner)
    assert out.ok
    return tmp_path / "s.db"


def test_rliable_scores_have_runs_by_tasks(store: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "scores.json"
    assert main(["export", "--store", str(store), "--rliable", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["rliable"]["tasks"] == ["map1", "map2"]
    payload = json.loads(out.read_text())
    scores = {k: np.array(v) for k, v in payload["scores"].items()}
    assert set(scores) == {"dqn+uniform", "elastic+uniform"}
    assert scores["dqn+uniform"].shape == (4, 2)
    assert np.allclose(scores["dqn+uniform"][:, 0], [0.10, 0.11, 0.12, 0.13])
    assert np.allclose(scores["elastic+uniform"][:, 1], [0.50, 0.51, 0.52, 0.53])
    assert payload["metric"] == "final_success"


def test_rliable_of_a_half_done_experiment_says_what_it_leaves_out(tmp_path: Path, capsys) -> None:
    from perdpp.bench.store import CellRecord, Store

    spec = merge_flags(GridSpec(name="half"), runs="dqn:uniform", maps="map1", seeds="0-3")
    assert run_experiment(expand(spec), str(tmp_path / "s.db"), runner=scored_runner).ok
    more = expand(merge_flags(GridSpec(name="half"), runs="dqn:uniform,elastic:uniform", maps="map1", seeds="0-3"))
    records = [
        CellRecord(c.key, c.config_hash, c.seed, c.agent, c.sampler, c.map, c.config, c.label, c.variant)
        for c in more.cells
    ]
    with Store(tmp_path / "s.db") as st:  # the grid grows: elastic's 4 cells are registered, none run
        st.register_experiment("half", records, source="test")
    capsys.readouterr()
    assert main(["export", "--store", str(tmp_path / "s.db"), "--rliable", str(tmp_path / "r.json")]) == 0
    err = capsys.readouterr().err
    assert "--rliable: half has 4 of 8 cells done; the scores hold the finished runs only" in err
    assert set(json.loads((tmp_path / "r.json").read_text())["scores"]) == {"dqn+uniform"}


def test_rliable_bad_requests_are_one_line(store: Path, tmp_path: Path, capsys) -> None:
    assert main(["export", "--store", str(store), "--rliable", str(tmp_path / "x.json"), "--experiment", "nope"]) == 2
    assert "not in the store" in capsys.readouterr().err
    assert main(["export", "--store", str(store), "--rliable", str(tmp_path / "x.json"), "--metric", "nope"]) == 2
    assert "not a result field" in capsys.readouterr().err
    assert main(["export", "--store", str(store)]) == 2
    assert "--csv" in capsys.readouterr().err


def test_iqm_ci_agrees_with_scipy_bootstrap() -> None:
    """One task, percentile method: both bootstrap the same statistic; the ends agree within Monte-Carlo noise."""
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.beta(2, 5, 14), rng.uniform(0.7, 0.9, 6)])
    ours = stats.iqm_ci(x, reps=20_000, seed=1)
    ref = scipy.stats.bootstrap(
        (x,),
        lambda a, axis: scipy.stats.trim_mean(a, 0.25, axis=axis),
        confidence_level=0.95,
        n_resamples=20_000,
        method="percentile",
        random_state=np.random.default_rng(2),
        vectorized=True,
    )
    assert ours.point == pytest.approx(scipy.stats.trim_mean(x, 0.25))
    width = ref.confidence_interval.high - ref.confidence_interval.low
    assert ours.low == pytest.approx(ref.confidence_interval.low, abs=0.03 * width + 1e-3)
    assert ours.high == pytest.approx(ref.confidence_interval.high, abs=0.03 * width + 1e-3)


def test_results_csv_carries_the_revision_and_the_multi_agent_finals(store: Path, tmp_path: Path) -> None:
    import csv

    from perdpp.bench.revision import RESULTS_REVISION

    assert main(["export", "--store", str(store), "--csv", str(tmp_path / "csv")]) == 0
    with open(tmp_path / "csv" / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 16 and {r["revision"] for r in rows} == {str(RESULTS_REVISION)}
    assert "final_joint_success" in rows[0] and rows[0]["final_joint_success"] == ""


def test_an_export_clears_what_a_killed_export_of_the_same_target_left(store: Path, tmp_path: Path) -> None:
    import subprocess
    import sys

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "csv"
    left_dir = tmp_path / f".csv.{dead.pid}.abc123"
    left_dir.mkdir()
    (left_dir / "runs.csv").write_text("half written")
    left_file = tmp_path / f".scores.jsonl.xz.{dead.pid}.def456"
    left_file.write_text("half")
    alive = tmp_path / f".csv.{os.getppid()}.ghi789"  # a running export's (its pid is alive): left alone
    alive.mkdir()
    other = tmp_path / f".other.{dead.pid}.jkl"  # another target's
    other.mkdir()
    assert main(["export", "--store", str(store), "--csv", str(out)]) == 0
    assert not left_dir.exists() and alive.exists() and other.exists()
    assert main(["export", "--store", str(store), "--jsonl", str(tmp_path / "scores.jsonl.xz")]) == 0
    assert not left_file.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(f".csv.{os.getpid()}")]
