"""Leaderboard pages from a small real store: tables, verdicts, figures, output folder."""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path

import pytest

from perdpp.bench import stats
from perdpp.bench.executors.experiment import run_experiment
from perdpp.bench.grid import GridSpec, expand, merge_flags
from perdpp.bench.leaderboard import ordering_verdict, value_verdict, write_leaderboards
from perdpp.bench.store import Store

TINY_SET = [
    "train.epochs=3",
    "train.epoch_steps=100",
    "train.final_window=2",
    "agent.learning_starts=50",
    "env.max_episode_steps=50",
    "elastic.bank_size=32",
    "elastic.refit_every=20",
]


@pytest.fixture(scope="module")
def small_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("lb") / "small.db"
    spec = merge_flags(
        GridSpec(name="paperlike"),
        runs="dqn:uniform,elastic:uniform,pded",
        maps="map1,map3",
        seeds="0-2",
        sets=TINY_SET,
    )
    spec.description = "A tiny paper-shaped grid."
    out = run_experiment(expand(spec), str(path))
    assert out.ok and out.done_after == 18
    return path


def _links(page: str) -> list[str]:
    return re.findall(r"!\[[^\]]*\]\(([^)]+)\)", page)


def test_page_has_tables_and_figures(small_store: Path, tmp_path: Path) -> None:
    with Store(small_store) as st:
        files = write_leaderboards(st, tmp_path / "lb", reps=500)
    page_path = tmp_path / "lb" / "paperlike.md"
    assert page_path in files and (tmp_path / "lb" / "index.md") in files
    page = page_path.read_text()
    for heading in (
        "# Leaderboard: paperlike",
        "## Paper vs this suite",
        "## Map 1 (map1)",
        "## Map 3 (map3)",
        "## Probability of improvement",
        "## Aggregate over 2 maps",
        "## Elastic step length",
        "## Every seed",
    ):
        assert heading in page, heading
    # Header metadata.
    for field in ("**Commit:**", "**Versions:**", "**Machine:**", "**Seeds:** 0-2", "**Protocol:**"):
        assert field in page
    # Per map, one row per agent x sampler with IQM [CI] and mean +- std.
    map1 = page.split("## Map 1 (map1)")[1].split("## ")[0]
    for label in ("dqn+uniform", "elastic+uniform", "pded"):
        assert re.search(rf"\| {re.escape(label)} \| 3 \| [\d.]+ \[[\d.]+, [\d.]+\] \| [\d.]+ \+- [\d.]+ \|", map1)
    from perdpp import envs

    assert f"Oracle's shortest path: {envs.solve(envs.load_map('map1')).length} moves" in map1
    # PoI of PDED over both baselines, per map and over all maps.
    poi = page.split("## Probability of improvement")[1].split("## Aggregate")[0]
    assert poi.count("pded vs dqn+uniform") == 3 and poi.count("pded vs elastic+uniform") == 3
    # Paper comparison: verdicts by the fixed rule; epochs not comparable; off-protocol note.
    paper = page.split("## Paper vs this suite")[1].split("## Map 1")[0]
    assert "| 51.9 |" in paper and "not comparable (the paper does not state its epoch length)" in paper
    assert re.search(r"\*\*(supported|contradicted|inconclusive)\*\*", paper)
    assert "does not run the paper protocol" in paper and "**What this means.**" in paper
    # Every seed listed.
    seeds = page.split("## Every seed")[1]
    assert len(re.findall(r"^\| map[13] \|", seeds, flags=re.M)) == 18
    # Every linked figure exists and is a PNG.
    links = _links(page)
    assert {
        "paperlike_figures/curves_map1.png",
        "paperlike_figures/paths_map3.png",
        "paperlike_figures/profile.png",
        "paperlike_figures/d_hist.png",
    } <= set(links)
    for link in links:
        data = (tmp_path / "lb" / link).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 2000
    index = (tmp_path / "lb" / "index.md").read_text()
    assert "[paperlike](paperlike.md)" in index and "18/18" in index


@pytest.mark.parametrize("dirty", [False, True])
def test_mixed_commits_are_stated_and_dirty_ones_warned(small_store: Path, tmp_path: Path, dirty: bool) -> None:
    copy = tmp_path / "mixed.db"
    src = sqlite3.connect(small_store)
    dst = sqlite3.connect(copy)
    src.backup(dst)
    src.close()
    dst.execute("UPDATE runs SET git_dirty = 0")  # as on a clean checkout, whatever this one is
    dst.execute(
        "UPDATE runs SET git_commit = 'feedface00', git_dirty = ? WHERE run_id = (SELECT MIN(run_id) FROM runs)",
        (int(dirty),),
    )
    dst.commit()
    dst.close()
    with Store(copy) as st:
        write_leaderboards(st, tmp_path / "lb", reps=200)
    page = (tmp_path / "lb" / "paperlike.md").read_text()
    assert "`feedface00`" in page
    if dirty:
        assert "**Warning:** these results mix 2 commits" in page and "**Commits:**" not in page
    else:
        assert (
            "**Commits:** 2 commits, all of results revision" in page and "**Warning:** these results mix" not in page
        )


def test_cli_writes_under_results_by_default(small_store: Path, tmp_path: Path, monkeypatch, capsys, cli) -> None:
    monkeypatch.chdir(tmp_path)
    code, out, err = cli("leaderboard", "--store", str(small_store), "--reps", "200", capsys=capsys)
    assert code == 0, err
    assert (tmp_path / "results" / "leaderboards" / "paperlike.md").exists()
    assert not (tmp_path / "leaderboards").exists()
    code, _, err = cli("leaderboard", "--store", str(small_store), "--experiment", "nope", capsys=capsys)
    assert code == 2 and "unknown experiment 'nope'" in err and "paperlike" in err


def test_verdict_rules() -> None:
    assert value_verdict(51.9, stats.Interval(50.0, 45.0, 55.0)) == "reproduced"
    assert value_verdict(51.9, stats.Interval(40.0, 35.0, 45.0)) == "not reproduced"
    assert ordering_verdict(stats.Interval(0.8, 0.6, 0.95)) == "supported"
    assert ordering_verdict(stats.Interval(0.2, 0.05, 0.45)) == "contradicted"
    assert ordering_verdict(stats.Interval(0.55, 0.3, 0.8)) == "inconclusive"
    assert ordering_verdict(stats.Interval(0.5, 0.5, 0.7)) == "inconclusive"  # the end must be *above* 0.5


def rule_runner(task, progress) -> list[dict]:
    """Scores by the elastic rule: 'section' always beats 'table' (a known answer)."""
    high = task.config["elastic.rule"] == "section"
    return [
        {
            "seed": s,
            "map_digest": "x",
            "final_success": (0.7 if high else 0.2) + s / 100,
            "convergence_epoch": 2,
            "curve": [{"epoch": 1, "success_rate": 0.1}, {"epoch": 2, "success_rate": 0.2}],
        }
        for s in task.seeds
    ]


def test_swept_options_and_variant_comparisons(tmp_path: Path) -> None:
    spec = merge_flags(GridSpec(name="sweepy"), runs="elastic:uniform,pded", maps="map1,map2", seeds="0-3")
    spec.sweep = {"elastic.rule": ["table", "section"], "elastic.noise": ["different", "same"]}
    out = run_experiment(expand(spec), str(tmp_path / "s.db"), runner=rule_runner)
    assert out.ok and out.done_after == 2 * 2 * 4 * 4
    with Store(tmp_path / "s.db") as st:
        write_leaderboards(st, tmp_path / "lb", reps=300)
    page = (tmp_path / "lb" / "sweepy.md").read_text()
    effect = page.split("## Effect of each swept option")[1].split("\n## ")[0]
    rows = [ln for ln in effect.splitlines() if ln.startswith("| `elastic.rule`: section vs table")]
    assert len(rows) == 4 and all("1.00 [1.00, 1.00] | supported" in ln for ln in rows)
    noise = [ln for ln in effect.splitlines() if ln.startswith("| `elastic.noise`: same vs different")]
    assert len(noise) == 4 and all("0.50" in ln and "inconclusive" in ln for ln in noise)
    poi = page.split("## Probability of improvement")[1].split("\n## ")[0]
    assert "pded [elastic.rule=section,elastic.noise=same] vs elastic+uniform [elastic.rule=section," in poi
