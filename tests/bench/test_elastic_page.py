"""The elastic page: its pre-registered step-length test, the default-choosing rule, and the page on a small store."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from perdpp.agents import config as agent_config
from perdpp.bench import grid
from perdpp.bench.leaderboard import elastic_rule, write_leaderboards
from perdpp.bench.leaderboard.elastic_rule import TABLE_3_1, Setting
from perdpp.bench.leaderboard.sections.elastic_curves import buckets
from perdpp.bench.store import CellRecord, Store, cell_key

from lb_synthetic import commit_cells

REPS = 300
MAPS = ("map1", "map2", "map3")


def _curve(steps: list[float], **extra: list[Any]) -> list[dict[str, Any]]:
    return [
        {
            "epoch": i + 1,
            "mean_steps": s,
            "stored": 100 if s else 0,
            "success_rate": 0.5,
            **{k: v[i] for k, v in extra.items()},
        }
        for i, s in enumerate(steps)
    ]


def _decreasing(rng: np.random.Generator, epochs: int = 100) -> list[float]:
    return list(np.linspace(4.0, 2.0, epochs) + rng.uniform(0, 0.05, epochs))


def _flat(rng: np.random.Generator, epochs: int = 100) -> list[float]:
    return list(2.5 + rng.normal(0, 0.2, epochs))


# -- the step-length test ------------------------------------------------------------------------


def test_windows_are_the_first_and_last_tenth_of_the_epochs() -> None:
    assert elastic_rule.windows(100) == (range(1, 11), range(91, 101))
    assert elastic_rule.windows(6) == (range(1, 2), range(6, 7))


def test_a_clear_decrease_passes_on_every_seed() -> None:
    rng = np.random.default_rng(0)
    pairs = [elastic_rule.early_late(_curve(_decreasing(rng))) for _ in range(10)]
    t = elastic_rule.step_test([p[0] for p in pairs], [p[1] for p in pairs], reps=REPS)
    assert t.seeds == 10 and t.prob is not None
    assert t.prob.point == 1.0 and t.passed


def test_a_flat_step_length_fails() -> None:
    rng = np.random.default_rng(1)
    pairs = [elastic_rule.early_late(_curve(_flat(rng))) for _ in range(10)]
    t = elastic_rule.step_test([p[0] for p in pairs], [p[1] for p in pairs], reps=REPS)
    assert t.prob is not None and t.prob.low <= 0.5 and not t.passed


def test_a_growing_step_length_fails() -> None:
    rng = np.random.default_rng(2)
    pairs = [elastic_rule.early_late(_curve(_decreasing(rng)[::-1])) for _ in range(10)]
    t = elastic_rule.step_test([p[0] for p in pairs], [p[1] for p in pairs], reps=REPS)
    assert t.prob is not None and t.prob.point == 0.0 and not t.passed


def test_ties_count_half_and_an_all_tie_map_fails() -> None:
    t = elastic_rule.step_test([3.0] * 10, [3.0] * 10, reps=REPS)
    assert t.prob is not None and t.prob.point == 0.5 and t.prob.low == 0.5 and not t.passed
    mixed = elastic_rule.step_test([3.0, 4.0, 2.0, 5.0], [3.0, 1.0, 3.0, 1.0], reps=REPS)
    assert mixed.prob is not None and mixed.prob.point == pytest.approx((0.5 + 1 + 0 + 1) / 4)


def test_epochs_that_stored_nothing_are_skipped() -> None:
    steps = [0.0] * 5 + [4.0] * 5 + [3.0] * 80 + [2.0] * 9 + [0.0]
    early, late = elastic_rule.early_late(_curve(steps))
    assert (early, late) == (4.0, 2.0)
    # stored = 0 is skipped even where mean_steps has a value; a curve without `stored` reads mean_steps 0 as none.
    curve = _curve([5.0] * 100)
    curve[0]["stored"] = 0
    curve[0]["mean_steps"] = 99.0
    assert elastic_rule.early_late(curve) == (5.0, 5.0)
    old = [{"epoch": i + 1, "mean_steps": 0.0 if i == 0 else 3.0} for i in range(100)]
    assert elastic_rule.early_late(old) == (3.0, 3.0)


def test_a_seed_without_a_window_is_left_out_and_one_seed_gives_no_interval() -> None:
    rng = np.random.default_rng(3)
    empty = elastic_rule.early_late(_curve([0.0] * 100))
    assert all(np.isnan(empty))
    e, lt = elastic_rule.early_late(_curve(_decreasing(rng)))
    t = elastic_rule.step_test([e, empty[0]], [lt, empty[1]], reps=REPS)
    assert t.seeds == 1 and not t.passed  # a lone seed that decreases is no evidence
    assert elastic_rule.step_test([np.nan], [np.nan]).prob is None


# -- the default-choosing rule -------------------------------------------------------------------


def _all(ok: bool) -> dict[str, bool]:
    return dict.fromkeys(MAPS, ok)


def test_the_only_configuration_passing_on_every_map_is_the_default() -> None:
    chosen = Setting("section", "same", 16)
    passes = {
        TABLE_3_1: {"map1": True, "map2": True, "map3": False},
        chosen: _all(True),
        Setting("section", "different", 8): _all(False),
    }
    choice = elastic_rule.choose_default(passes, MAPS)
    assert choice.setting == chosen and choice.by_rule and choice.candidates == (chosen,)
    assert "only configuration" in choice.reason()


def test_ties_are_broken_by_rule_then_cap_then_noise() -> None:
    passing = [
        Setting("section", "different", 4),
        Setting("table", "own-cluster", 8),
        Setting("table", "same", 8),
        Setting("table", "different", 16),
    ]
    choice = elastic_rule.choose_default({s: _all(True) for s in passing}, MAPS)
    assert choice.setting == Setting("table", "same", 8)  # table first; cap 8 < 16; same before own-cluster
    assert choice.candidates == (
        Setting("table", "same", 8),
        Setting("table", "own-cluster", 8),
        Setting("table", "different", 16),
        Setting("section", "different", 4),
    )
    assert "tie-break" in choice.reason()
    noise_only = [Setting("section", n, 8) for n in ("own-cluster", "same", "different")]
    assert elastic_rule.choose_default({s: _all(True) for s in noise_only}, MAPS).setting == noise_only[-1]


def test_none_passing_keeps_the_table_3_1_reading_and_says_so() -> None:
    passes = {Setting("section", "same", 16): {"map1": True, "map2": True}, TABLE_3_1: _all(False)}
    choice = elastic_rule.choose_default(passes, MAPS)  # a missing map fails the configuration
    assert choice.setting == TABLE_3_1 and not choice.by_rule and choice.candidates == ()
    assert "No configuration passes" in choice.reason() and "Table 3.1 reading stays" in choice.reason()


# -- the page on a small store -------------------------------------------------------------------

#: (configuration, step-length shape) of the synthetic grid: two pass, two do not.
GRID = {
    Setting("table", "different", 4): "flat",
    Setting("table", "same", 8): "decreasing",
    Setting("section", "different", 4): "decreasing",
    Setting("section", "same", 8): "flat",
}
SEEDS = range(100, 104)
EPOCHS = 20


def _result(
    rng: np.random.Generator, cfg: agent_config.ExperimentConfig, seed: int, shape: str, diagnostics: bool
) -> dict[str, Any]:
    steps = _decreasing(rng, EPOCHS) if shape == "decreasing" else _flat(rng, EPOCHS)
    extra: dict[str, list[Any]] = {}
    if diagnostics:
        extra = {
            "cap_share": list(rng.uniform(0.2, 0.4, EPOCHS)),
            "noise_share": [0.5] * EPOCHS,
            "clusters": [3] * EPOCHS,
            "q_mean_abs": [1.5] * EPOCHS,
            "greedy_cycle": [True, False] * (EPOCHS // 2),
        }
    flat = cfg.flat()
    return {
        "agent": flat["agent.name"],
        "sampler": flat["sampler.name"],
        "map": flat["env.map"],
        "map_digest": "d-" + flat["env.map"],
        "seed": seed,
        "config": flat,
        "config_hash": agent_config.config_hash(cfg),
        "final_success": float(rng.uniform(0, 1)),
        "wall_s": 1.0,
        "d_hist": [10, 20, 30, 40],
        "curve": _curve(steps, **extra),
        "env_steps": 100,
    }


def _experiment(
    store: Store,
    rng: np.random.Generator,
    name: str,
    runs: list[tuple[str, str, Setting, str]],
    sweep: dict[str, list[Any]],
    diagnostics: bool,
) -> None:
    cells, results = [], []
    for agent, sampler, setting, shape in runs:
        over = dict(zip(elastic_rule.KEYS, (setting.rule, setting.noise, setting.max_d)))
        for m in MAPS:
            cfg = agent_config.build(agent, sampler, {"train.epochs": EPOCHS, "env.map": m, **over})
            h = agent_config.config_hash(cfg)
            label = "pded" if sampler == "per_dpp" else f"elastic+{sampler}"
            variant = setting.variant() if sweep else ""
            for seed in SEEDS:
                cells.append(CellRecord(cell_key(h, seed), h, seed, agent, sampler, m, cfg.flat(), label, variant))
                results.append(_result(rng, cfg, seed, shape, diagnostics))
    spec = {
        "name": name,
        "maps": list(MAPS),
        "seeds": f"{SEEDS[0]}-{SEEDS[-1]}",
        "sweep": sweep,
        "runs": ["elastic:uniform"],
    }
    store.register_experiment(name, cells, source=f"preset {name}", description="Synthetic.", protocol="p", spec=spec)
    commit_cells(store, cells, results)


@pytest.fixture(scope="module")
def elastic_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("elastic") / "store.db"
    rng = np.random.default_rng(7)
    sweep = {"elastic.rule": ["table", "section"], "elastic.noise": ["different", "same"], "elastic.max_d": [4, 8]}
    with Store(path) as store:
        # Two of the eight swept configurations ran (and one older store without diagnostics)...
        _experiment(
            store,
            rng,
            "elastic",
            [("elastic", "uniform", s, shape) for s, shape in GRID.items()],
            sweep,
            diagnostics=True,
        )
        # ...and the per_dpp follow-ups at the Table 3.1 reading and at the chosen configuration.
        _experiment(store, rng, "elastic-pded", [("elastic", "per_dpp", TABLE_3_1, "flat")], {}, diagnostics=False)
        _experiment(
            store,
            rng,
            "elastic-pded-chosen",
            [("elastic", "per_dpp", Setting("table", "same", 8), "decreasing")],
            {},
            diagnostics=False,
        )
    return path


def test_the_store_default_is_the_rules_choice(elastic_store: Path) -> None:
    with Store(elastic_store) as store:
        choice = elastic_rule.default_from_store(store, reps=REPS)
        with pytest.raises(ValueError, match="unknown experiment 'nope'.*valid: elastic"):
            elastic_rule.default_from_store(store, "nope")
    assert choice.by_rule and choice.setting == Setting("table", "same", 8)
    assert choice.candidates == (Setting("table", "same", 8), Setting("section", "different", 4))


def test_the_page_states_its_rules_before_its_results(elastic_store: Path, tmp_path: Path) -> None:
    with Store(elastic_store) as store:
        files = write_leaderboards(store, tmp_path, experiments=["elastic"], reps=REPS)
    assert {f.name for f in files} >= {"elastic.md", "elastic.csv", "index.md"}
    page = (tmp_path / "elastic.md").read_text(encoding="utf-8")
    order = [
        page.index(h)
        for h in (
            "# Leaderboard: elastic",
            "## Pre-registered test",
            "## Rule that chooses",
            "## Outcome",
            "## Per configuration and map",
            "## Diagnostics over training",
        )
    ]
    assert order == sorted(order)
    assert "perdpp bench --preset elastic`" in page and "One cell alone" in page
    assert "- **Default:** `rule=table, noise=same, max_d=8` (chosen by the rule)" in page
    assert "**Provisional:** 12 of 24" in page  # four of eight configurations ran
    # The follow-ups are on the page, beside the uniform rows, and their commands are given.
    assert (
        "perdpp bench --preset elastic-pded --experiment elastic-pded-chosen --set elastic.rule=table "
        "--set elastic.noise=same --set elastic.max_d=8` (in this page)" in page
    )
    rows = [
        line
        for line in page.splitlines()
        if line.startswith("| table | same | 8 |") and line.split(" | ")[3] in ("uniform", "per_dpp")
    ]
    assert [r.split(" | ")[3] for r in rows] == ["uniform"] * 3 + ["per_dpp"] * 3
    assert all("**pass**" in r for r in rows)
    flat = [line for line in page.splitlines() if line.startswith("| table | different | 4 | uniform |")]
    assert len(flat) == 3 and all("| fail |" in r for r in flat)
    # The follow-ups' curves lack the diagnostics: shown as a dash, not as zero.
    pd = [line for line in page.splitlines() if line.startswith("| table | different | 4 | per_dpp |")]
    assert pd and all(r.rstrip(" |").endswith("– | – | –") for r in pd)
    assert "<summary>rule=table, noise=same, max_d=8, sampler uniform (the default)</summary>" in page
    assert "| map1 | greedy rollout loops (% of seeds) | 50.0 |" in page
    assert "| map1 | mean abs TD error | – |" in page


def test_the_page_data_has_every_run(elastic_store: Path, tmp_path: Path) -> None:
    with Store(elastic_store) as store:
        write_leaderboards(store, tmp_path, experiments=["elastic"], reps=REPS)
    with open(tmp_path / "data" / "elastic.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == (len(GRID) + 2) * len(MAPS) * len(SEEDS)
    assert {r["experiment"] for r in rows} == {"elastic", "elastic-pded", "elastic-pded-chosen"}
    assert {(r["elastic.rule"], r["elastic.max_d"]) for r in rows if r["sampler"] == "per_dpp"} == {
        ("table", "4"),
        ("table", "8"),
    }
    first = (tmp_path / "data" / "elastic.csv").read_bytes()
    stale = tmp_path / "data" / "elastic-curves.csv.gz"  # the older layout's second copy of the curves
    stale.write_bytes(b"old")
    with Store(elastic_store) as store:
        write_leaderboards(store, tmp_path, experiments=["elastic"], reps=REPS)
    assert (tmp_path / "data" / "elastic.csv").read_bytes() == first  # same runs, same bytes
    assert not stale.exists()


def test_buckets_cut_the_epochs_in_tenths() -> None:
    assert buckets(100)[0] == range(1, 11) and buckets(100)[-1] == range(91, 101) and len(buckets(100)) == 10
    assert buckets(6) == [range(i, i + 1) for i in range(1, 7)]


def test_the_presets_cross_rule_noise_and_cap_on_the_paper_maps() -> None:
    spec = grid.load_preset("elastic")
    assert spec.runs == ["elastic:uniform"] and spec.maps == list(MAPS) and spec.seeds == "100-109"
    assert spec.sweep == {
        "elastic.rule": ["table", "section"],
        "elastic.noise": ["different", "same", "own-cluster"],
        "elastic.max_d": [4, 8, 16],
    }
    assert spec.set["train.epochs"] == 100 and spec.set["train.epoch_steps"] == 500
    assert spec.set["env.max_episode_steps"] == 100
    follow = grid.load_preset("elastic-pded")
    assert follow.runs == ["pded"] and follow.maps == spec.maps and follow.seeds == spec.seeds
    assert {k: follow.set[k] for k in elastic_rule.KEYS} == dict(
        zip(elastic_rule.KEYS, (TABLE_3_1.rule, TABLE_3_1.noise, TABLE_3_1.max_d))
    )
    assert {k: v for k, v in follow.set.items() if k not in elastic_rule.KEYS} == spec.set
