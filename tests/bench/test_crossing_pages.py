"""The replay crossings: their presets, the nested bootstrap, and their pages on small synthetic stores."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from perdpp.agents import config as agent_config
from perdpp.bench import grid, stats
from perdpp.bench.grid import load_preset
from perdpp.bench.leaderboard import FigureDir, build_page, replay, sections, write_leaderboards
from perdpp.bench.leaderboard.page_spec import Comparison, PageSpec, from_mapping
from perdpp.bench.leaderboard.pages import section_order
from perdpp.bench.leaderboard.sections import crossing, levelling, profiles, sampler_diag, transfer
from perdpp.bench.store import CellRecord, Store, cell_key

from lb_synthetic import commit_cells

REPS = 300
EPOCHS = 20
SMALL = {"train.epochs": EPOCHS, "train.epoch_steps": 100, "train.final_window": 2}
DIAG = ("batch_spread", "batch_logdet", "reuse_top1", "reuse_gini", "start_cells")


# -- presets ---------------------------------------------------------------------


def _keys(name: str) -> dict[tuple[str, str, int], str]:
    return {(c.label, c.map, c.seed): c.key for c in grid.expand(grid.load_preset(name)).cells}


def test_replay_paper_maps_preset_crosses_12_combinations_and_shares_the_paper_cells() -> None:
    exp = grid.expand(grid.load_preset("replay-paper-maps"))
    combos = {(c.agent, c.sampler) for c in exp.cells}
    assert combos == {(a, s) for a in ("dqn", "nstep", "elastic") for s in ("uniform", "per", "dpp", "per_dpp")}
    assert {c.map for c in exp.cells} == {"map1", "map2", "map3"}
    assert len(exp.cells) == 12 * 3 * 10
    assert {c.config["agent.n_step"] for c in exp.cells if c.agent == "nstep"} == {3}
    assert {
        (c.config["train.epochs"], c.config["train.epoch_steps"], c.config["env.max_episode_steps"]) for c in exp.cells
    } == {(100, 500, 100)}
    mine = _keys("replay-paper-maps")
    paper = _keys("paper")
    shared = {k: v for k, v in paper.items() if k[2] in range(10)}  # the paper page has seeds 0-19
    assert len(shared) == 90 and all(mine.get(k) == v for k, v in shared.items())  # pded = elastic:per_dpp


def test_replay_generated_preset_trains_on_ten_maps_per_family_and_evaluates_on_twenty_held_out() -> None:
    exp = grid.expand(grid.load_preset("replay-generated"))
    assert {(c.agent, c.sampler) for c in exp.cells} == {
        (a, s) for a in ("dqn", "nstep", "elastic") for s in ("uniform", "per", "per_dpp")
    }
    fams = {}
    for c in exp.cells:
        fams.setdefault(replay.stratum_of(c.map), set()).add(c.map)
    assert {f: len(m) for f, m in fams.items()} == {"sparse16": 10, "dense16": 10, "rooms16": 10}
    assert len(exp.cells) == 9 * 30 * 3
    assert {c.config["env.random_start"] for c in exp.cells} == {True}
    assert {c.config["train.epochs"] for c in exp.cells} == {60}
    held = exp.cells[0].eval_maps
    for fam, train_maps in fams.items():
        own = {m for m in held if replay.stratum_of(m) == fam}
        assert len(own) >= 20 and not own & train_maps


# -- the nested bootstrap ----------------------------------------------------------


def _nested(values: dict[str, dict[str, list[float]]]) -> replay.Nested:
    return replay.Nested({s: {m: np.asarray(v, dtype=float) for m, v in maps.items()} for s, maps in values.items()})


def test_one_map_strata_give_the_usual_stratified_statistics() -> None:
    rng = np.random.default_rng(0)
    x, y = rng.uniform(size=(8, 3)), rng.uniform(size=(8, 3))
    nx = _nested({f"map{t}": {f"map{t}": x[:, t].tolist()} for t in range(3)})
    ny = _nested({f"map{t}": {f"map{t}": y[:, t].tolist()} for t in range(3)})
    ci = replay.iqm_ci(nx, reps=REPS)
    assert ci.point == pytest.approx(stats.iqm(x)) and ci.low <= ci.point <= ci.high
    assert replay.poi(nx, ny, reps=REPS).point == pytest.approx(stats.probability_of_improvement(x, y, reps=10).point)


def test_the_bootstrap_resamples_maps_within_a_family() -> None:
    # Seeds agree on each map, maps differ: only resampling maps can make the interval wide.
    fam = _nested({"fam": {f"fam@{i}": [i / 10] * 3 for i in range(10)}})
    ci = replay.iqm_ci(fam, reps=REPS)
    assert ci.high - ci.low > 0.1


def test_probability_of_improvement_reads_dominance_and_ties() -> None:
    base = {"fam": {f"fam@{i}": [0.1, 0.2, 0.3] for i in range(4)}}
    better = {"fam": {f"fam@{i}": [0.8, 0.9, 0.95] for i in range(4)}}
    same = replay.poi(_nested(base), _nested(base), reps=REPS)
    assert same.point == pytest.approx(0.5) and same.low < 0.5 < same.high
    top = replay.poi(_nested(better), _nested(base), reps=REPS)
    assert (top.point, top.low, top.high) == (1.0, 1.0, 1.0)
    assert np.isnan(replay.poi(_nested(base), _nested({"other": {"other@0": [1.0]}}), reps=REPS).point)


def test_spearman_matches_scipy_with_ties() -> None:
    scipy_stats = pytest.importorskip("scipy.stats")
    a, b = [1, 2, 2, 3, 5, 4, 4], [0.1, 0.5, 0.4, 0.4, 0.9, 0.3, 0.8]
    assert replay.spearman(a, b) == pytest.approx(scipy_stats.spearmanr(a, b).statistic)
    assert np.isnan(replay.spearman([1, 1, 1], [1, 2, 3]))


# -- synthetic runs ------------------------------------------------------------------


def _curve(rng: np.random.Generator, final: float, *, rising: bool, diag: dict[str, float] | None) -> list[dict]:
    out = []
    for e in range(EPOCHS):
        level = final * (e + 1) / EPOCHS if rising else final
        ep: dict[str, Any] = {"epoch": e + 1, "success_rate": float(np.clip(level + rng.uniform(-0.005, 0.005), 0, 1))}
        for k in DIAG:
            ep[k] = None if diag is None else diag[k] * (1 + 0.01 * e)
        out.append(ep)
    return out


def _result(
    rng: np.random.Generator,
    agent: str,
    sampler: str,
    map_name: str,
    seed: int,
    cfg: dict[str, Any],
    *,
    heldout: list[str],
    rising: bool = False,
    diag: bool = True,
) -> dict[str, Any]:
    spread = {"uniform": 1.0, "per": 0.6, "dpp": 1.4, "per_dpp": 1.2}[sampler]
    final = float(np.clip(0.3 + 0.3 * spread + rng.normal(0, 0.03), 0, 1))
    d = (
        {
            "batch_spread": spread + rng.normal(0, 0.01),
            "batch_logdet": -10 / spread,
            "reuse_top1": 0.05 / spread,
            "reuse_gini": 0.3 / spread,
            "start_cells": 40 * spread,
        }
        if diag
        else None
    )
    res: dict[str, Any] = {
        "agent": "pded" if (agent, sampler) == ("elastic", "per_dpp") else agent,
        "sampler": sampler,
        "map": map_name,
        "map_digest": "d-" + map_name,
        "seed": seed,
        "config": cfg,
        "config_hash": agent_config.config_hash(agent_config.from_flat(cfg)),
        "final_success": final,
        "convergence_epoch": 3,
        "greedy_success": True,
        "path_length": 30,
        "turns": 4,
        "best_path_length": 30,
        "best_turns": 4,
        "best_epoch": 2,
        "optimal_length": 30,
        "optimal_turns": 4,
        "optimal_path": [[0, 0]],
        "env_steps": EPOCHS * 100,
        "updates": 10,
        "wall_s": 60.0,
        "steps_per_s": 33.0,
        "final_path": [[0, 0]],
        "best_path": [[0, 0]],
        "timing": {},
        "d_hist": [],
        "group_seeds": [seed],
        "curve": _curve(rng, final, rising=rising, diag=d),
    }
    if heldout:
        recs = [
            {
                "map": m,
                "success": float(rng.random() < final),
                "length": 33.0,
                "optimal_length": 30,
                "turns": 5.0,
                "optimal_turns": 4,
            }
            for m in heldout
        ]
        for r in recs:
            if not r["success"]:
                r["length"] = None
        res["heldout"] = recs
        res["heldout_success"] = float(np.mean([r["success"] for r in recs]))
    return res


def _register(
    store: Store,
    name: str,
    samplers: tuple[str, ...],
    maps: list[str],
    seeds: int,
    heldout: list[str],
    overrides: dict[str, Any],
    rng: np.random.Generator,
    source: str | None = None,
    spec: dict[str, Any] | None = None,
    **kw: Any,
) -> None:
    cells, results = [], []
    for agent in ("dqn", "nstep", "elastic"):
        for sampler in samplers:
            for m in maps:
                paper = {"sampler.weights": "paper"} if sampler == "per_dpp" else {}  # as the presets run it
                cfg = agent_config.build(agent, sampler, {**SMALL, **overrides, **paper, "env.map": m})
                h = agent_config.config_hash(cfg)
                label = cfg.label if cfg.label == "pded" else f"{cfg.label}+{sampler}"
                for seed in range(seeds):
                    cells.append(CellRecord(cell_key(h, seed), h, seed, agent, sampler, m, cfg.flat(), label, ""))
                    results.append(
                        _result(
                            rng,
                            agent,
                            sampler,
                            m,
                            seed,
                            cfg.flat(),
                            heldout=heldout,
                            rising=kw.get("rising", lambda a, s: False)(agent, sampler),
                            diag=kw.get("diag", True),
                        )
                    )
    store.register_experiment(
        name,
        cells,
        source=source or f"preset {name}",
        description="Synthetic crossing.",
        protocol="tiny",
        spec=spec or {"name": name},
    )
    commit_cells(store, cells, results)


@pytest.fixture(scope="module")
def store_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("crossing") / "results.db"
    rng = np.random.default_rng(7)
    with Store(path) as store:
        _register(
            store,
            "replay-paper-maps",
            ("uniform", "per", "dpp", "per_dpp"),
            ["map1", "map2"],
            3,
            [],
            {},
            rng,
            diag=False,
        )
        fams = ["sparse16@0", "sparse16@1", "rooms16@0", "rooms16@1"]
        held = ["sparse16@10000", "sparse16@10001", "rooms16@10000", "rooms16@10001"]
        _register(
            store,
            "replay-generated",
            ("uniform", "per", "per_dpp"),
            fams,
            2,
            held,
            {"env.random_start": True},
            rng,
            rising=lambda a, s: s == "per",
        )
    return path


@pytest.fixture(scope="module")
def pages(store_path: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    out = tmp_path_factory.mktemp("pages")
    with Store(store_path) as store:
        write_leaderboards(store, out, reps=REPS)
    return {n: (out / f"{n}.md").read_text(encoding="utf-8") for n in ("replay-paper-maps", "replay-generated")}


def _page(store_path: Path, name: str):  # noqa: ANN202 - a Page
    with Store(store_path) as store:
        exp = next(e for e in store.experiments() if e["name"] == name)
        return build_page(name, exp, store.runs(name), REPS, "synthetic")


def _figs(tmp_path: Path) -> FigureDir:
    return FigureDir(tmp_path, tmp_path.name)


# -- pages ------------------------------------------------------------------------------


def test_the_comparisons_are_named_before_any_result(pages: dict[str, str]) -> None:
    for text in pages.values():
        named = text.index("## Comparisons named before the run")
        assert named < text.index("### Final success of every combination")
        assert "1. **Primary:** per_dpp[paper] against per" in text and "**exploratory**" in text
        assert named < text.index("## Map") if "## Map" in text else True
        assert "- **One cell alone:** `perdpp train" in text and "- **Made by:** `perdpp bench --preset" in text
        assert "### Wall time of the grid" in text


def test_primary_comparison_reads_the_synthetic_ordering(pages: dict[str, str]) -> None:
    # per_dpp's synthetic success is above per's in every run: P(per_dpp > per) must be 1.
    row = next(line for line in pages["replay-paper-maps"].splitlines() if line.startswith("| primary |"))
    assert "1.00 [1.00, 1.00]" in row
    assert "pooled over dqn, nstep, elastic" in row


def test_paper_maps_page_has_every_combination_and_each_sampler_against_uniform(pages: dict[str, str]) -> None:
    text = pages["replay-paper-maps"]
    grid_rows = [
        line
        for line in text.split("### Final success of every combination")[1].split("###")[0].splitlines()
        if line.startswith("| ") and "step mechanism" not in line
    ]
    assert len(grid_rows) == 12
    vs_uniform = text.split("### Each sampler against uniform")[1].split("##")[0]
    assert vs_uniform.count("vs uniform") == 9
    assert "| map1 | map2 | all maps |" in vs_uniform


def test_generated_page_strata_are_families(pages: dict[str, str]) -> None:
    text = pages["replay-generated"]
    assert "| sparse16 | rooms16 | all families |" in text
    assert "resamples maps within each family" in text


def test_levelling_rule_flags_the_cells_still_rising(store_path: Path, tmp_path: Path) -> None:
    lines = levelling.section(_page(store_path, "replay-generated"), _figs(tmp_path))
    rows = [line for line in lines if line.startswith("| ") and "levelled off |" not in line]
    assert rows
    for line in rows:
        sampler = line.split(" | ")[2]
        assert line.rstrip(" |").endswith("**no**" if sampler == "per" else "yes"), line
    text = "\n".join(lines)
    assert "epochs 19-20" in text and "epochs 17-18" in text and "**12 of 18**" in text


def test_tenths_of_a_curve() -> None:
    run = {"result": {"curve": [{"success_rate": e / 10} for e in range(10)]}}
    assert levelling.tenths(run) == pytest.approx((0.8, 0.9))
    assert levelling.tenths({"result": {"curve": []}}) is None


def test_transfer_keeps_the_own_family_apart(store_path: Path, tmp_path: Path) -> None:
    run = {
        "map": "rooms16@3",
        "result": {
            "heldout": [
                {"map": "rooms16@10000", "success": 1.0, "length": 12.0, "optimal_length": 10},
                {"map": "rooms16@10001", "success": 0.0, "length": None, "optimal_length": 8},
                {"map": "sparse16@10000", "success": 1.0, "length": 9.0, "optimal_length": 9},
            ]
        },
    }
    assert transfer.success(run) == 0.5
    assert transfer.success(run, transfer.other) == 1.0
    assert transfer.stretch(transfer.records(run, transfer.own)) == [1.2]
    text = "\n".join(transfer.section(_page(store_path, "replay-generated"), _figs(tmp_path)))
    assert "(2 maps per run" in text and "### Held-out maps of the other families (exploratory)" in text
    assert re.search(r"\| 1\.10 \(\d+\) \|", text)


def test_profiles_table_counts_runs_above_each_threshold(store_path: Path, tmp_path: Path) -> None:
    assert profiles.shares(np.array([0.05, 0.5, 0.95, np.nan])) == pytest.approx(
        [2 / 3, 2 / 3, 2 / 3, 2 / 3, 1 / 3, 1 / 3, 1 / 3, 1 / 3, 1 / 3]
    )
    lines = profiles.section(_page(store_path, "replay-paper-maps"), _figs(tmp_path))
    assert sum(1 for line in lines if line.startswith("| dqn |")) == 4


def test_sampler_diagnostics_missing_keys_read_as_dashes(store_path: Path, tmp_path: Path) -> None:
    text = "\n".join(sampler_diag.section(_page(store_path, "replay-paper-maps"), _figs(tmp_path)))
    assert "| dqn | per | 6 | – | – | – | – | – | – | – | – | – |" in text
    assert "`batch_spread`: not recorded by these runs" in text
    assert not list(tmp_path.glob("diag_*.png")) and "### Diagnostics over training" not in text


def test_sampler_diagnostics_say_whether_per_dpp_is_more_diverse_and_whether_that_goes_with_success(
    store_path: Path, tmp_path: Path
) -> None:
    text = "\n".join(sampler_diag.section(_page(store_path, "replay-generated"), _figs(tmp_path)))
    assert "`batch_spread` P(per_dpp[paper] > per) = 1.00 [1.00, 1.00]" in text
    assert "goes with higher final success" in text
    assert "### Diagnostics over training" in text and "epochs 1-4" in text and "epochs 17-20" in text
    assert all((tmp_path / f"diag_{k}.png").stat().st_size > 0 for k in DIAG)
    assert f"]({tmp_path.name}/diag_batch_spread.png)" in text


def _declared(preset: str) -> PageSpec:
    return from_mapping(load_preset(preset).page, preset)


def test_pages_show_the_sections_their_presets_declare() -> None:
    assert section_order(_declared("paper-v0")) == sections.page_order()
    assert section_order(_declared("replay-generated"))[:3] == ["header", "crossing", "levelling"]
    paper = section_order(_declared("paper"))
    assert "claims" in paper and "vs_paper" not in paper


def test_crossing_sections_say_nothing_on_a_page_that_does_not_cross(store_path: Path, tmp_path: Path) -> None:
    page = _page(store_path, "replay-paper-maps")
    page.runs = [r for r in page.runs if r["config"]["sampler.name"] == "uniform"]
    for name in _declared("replay-generated").sections:
        assert sections.get(name)(page, _figs(tmp_path)) == []


def test_the_primary_comparison_counts_only_step_mechanisms_with_both_samplers() -> None:
    def run(step: str, sampler: str) -> dict[str, Any]:
        return {"config": {"agent.name": step, "sampler.name": sampler, "sampler.weights": "inclusion"}}

    runs = [run("dqn", "per"), run("nstep", "per"), run("nstep", "per_dpp"), run("elastic", "uniform")]
    page = SimpleNamespace(declared=PageSpec(primary=Comparison("per_dpp", "per")))
    x, y, steps = crossing.primary_runs(runs, page)
    assert steps == ["nstep"] and x == [runs[2]] and y == [runs[1]]


def test_a_grid_run_in_pieces_reports_each_piece_and_their_sum() -> None:
    from perdpp.bench.leaderboard.sections.crossing import PIECE_GAP_S, wall_lines

    day = 1_800_000_000.0

    def run(h: str, wall: float, finished: float) -> dict:
        return {"config_hash": h, "group_seeds": "0,1,2", "finished_at": finished, "result": {"wall_s": wall}}

    # Two groups overlapping in one piece (0-100 s, 50-160 s), a third one a day later (60 s), each seen twice.
    runs = [run("a", 100.0, day + 100), run("b", 110.0, day + 160), run("c", 60.0, day + 86_400 + 60)] * 2
    text = " ".join(wall_lines(runs))
    assert "3 lockstep groups, 6 runs: 4.5 min of group wall time" in text
    assert "3.7 min of wall time in 2 pieces" in text and "(2.7 min)" in text and "(1.0 min)" in text
    assert f"more than {PIECE_GAP_S / 60:.0f} min" in text
    # Within the gap, one piece.
    assert "in 1 piece " in " ".join(wall_lines([run("a", 10.0, day + 10), run("b", 10.0, day + 10 + PIECE_GAP_S)]))


def test_the_100_epoch_generated_grid_differs_from_the_60_epoch_one_only_in_its_budget() -> None:
    short = grid.expand(grid.load_preset("replay-generated"))
    long = grid.expand(grid.load_preset("replay-generated-100"))
    assert {c.config["train.epochs"] for c in long.cells} == {100}

    def cells(exp):
        return sorted(
            (
                c.agent,
                c.sampler,
                c.map,
                c.seed,
                tuple(c.eval_maps),
                tuple(sorted((k, repr(v)) for k, v in c.config.items() if k != "train.epochs")),
            )
            for c in exp.cells
        )

    assert cells(short) == cells(long)
    assert _declared("replay-generated-100") == _declared("replay-generated")


def test_a_users_own_grid_gets_the_sections_and_comparisons_it_declares(tmp_path: Path) -> None:
    """An experiment run from flags (``--page-sections crossing --primary per,uniform``): its page has the
    crossing, named as declared, and shows none of the shipped pages' comparisons."""
    from perdpp.bench.grid import GridSpec, merge_flags

    spec = merge_flags(GridSpec(), name="mine", page_sections="crossing", primary="per,uniform", second=None)
    assert spec.page == {"sections": ["crossing"], "primary": {"x": "per", "y": "uniform"}}
    path = tmp_path / "mine.db"
    with Store(path) as store:
        _register(
            store,
            "mine",
            ("uniform", "per"),
            ["map1"],
            3,
            [],
            {},
            np.random.default_rng(3),
            source="flags",
            spec={**spec.to_dict(), "seeds": "0-2"},
            diag=False,
        )
        write_leaderboards(store, tmp_path / "lb", reps=REPS)
    text = (tmp_path / "lb" / "mine.md").read_text(encoding="utf-8")
    assert "## Comparisons named before the run" in text
    assert "1. **Primary:** per against uniform. Probability of improvement" in text
    assert "2. Every other comparison on this page is **exploratory**" in text
    assert "per_dpp" not in text and "PDED" not in text
    assert "--page-sections crossing --primary per,uniform --experiment mine" in text  # the command that remakes it


@pytest.mark.parametrize(
    "preset, crossing, cells",
    [
        ("replay-decomposition", "replay-paper-maps", 24 * 3 * 10),
        ("replay-decomposition-generated", "replay-generated", 24 * 30 * 3),
    ],
)
def test_replay_decomposition_presets_cross_eight_samplers_and_share_the_crossing_cells(
    preset: str, crossing: str, cells: int
) -> None:
    exp = grid.expand(grid.load_preset(preset))
    names = {(c.agent, replay.sampler_of({"config": c.config})) for c in exp.cells}
    samplers_ = ("uniform", "per", "per_rank", "laber", "per_laber", "dpp", "per_dpp[paper]", "per_dpp")
    assert names == {(a, s) for a in ("dqn", "nstep", "elastic") for s in samplers_}
    assert len(exp.cells) == cells
    rank = {(c.config["sampler.alpha"], c.config["sampler.beta0"]) for c in exp.cells if c.sampler == "per_rank"}
    assert rank == {(0.7, 0.5)}  # Schaul et al.'s rank-based values, by the preset
    mine = {c.key for c in exp.cells}
    assert {c.key for c in grid.expand(grid.load_preset(crossing)).cells} <= mine  # the crossing's cells are shared
    page = _declared(preset)
    assert (page.primary.x, page.primary.y) == ("per_dpp", "per_laber")
    assert (page.second.x, page.second.y) == ("per_laber", "per")


@pytest.mark.parametrize(
    "preset, reference, steps, samplers_, cells",
    [
        (
            "replay-decomposition-gym",
            "cleanrl-dqn",
            ("dqn", "nstep"),
            ("uniform", "per", "per_rank", "laber", "per_laber", "per_dpp"),
            12 * 2 * 10,
        ),
        (
            "replay-decomposition-minatar",
            "minatar-dqn",
            ("dqn",),
            ("uniform", "per", "per_laber", "per_dpp"),
            4 * 2 * 5,
        ),
    ],
)
def test_the_decomposition_on_gymnasium_tasks_runs_each_published_protocol_and_shares_its_uniform_cells(
    preset: str, reference: str, steps: tuple[str, ...], samplers_: tuple[str, ...], cells: int
) -> None:
    exp = grid.expand(grid.load_preset(preset))
    assert {(c.agent, replay.sampler_of({"config": c.config})) for c in exp.cells} == {
        (a, s) for a in steps for s in samplers_
    }
    assert len(exp.cells) == cells
    ref = grid.expand(grid.load_preset(reference))
    uniform = {c.key for c in exp.cells if c.sampler == "uniform" and c.agent == "dqn"}
    assert uniform and uniform <= {c.key for c in ref.cells}  # the reference page's runs are these cells
    protocol = {
        k: v for k, v in ref.cells[0].config.items() if k.startswith(("agent.", "train.")) and k != "agent.name"
    }
    for c in exp.cells:  # every cell under the reference protocol (n-step only adds its n)
        assert {k: c.config[k] for k in protocol} == protocol
    if preset.endswith("minatar"):
        assert {c.config["sampler.beta_steps"] for c in exp.cells if c.sampler != "uniform"} == {500000}
    page = _declared(preset)
    assert (page.primary.x, page.primary.y) == ("per_dpp", "per_laber") and "crossing" in page.sections
