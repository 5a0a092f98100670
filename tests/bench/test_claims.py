"""The paper page's claims and its rules, each on synthetic per-seed data (no training)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from perdpp import envs
from perdpp.agents import config as agent_config
from perdpp.bench import stats
from perdpp.bench.leaderboard import FigureDir, build_page, paper
from perdpp.bench.leaderboard.pages import page_sections, render_page
from perdpp.bench.leaderboard.sections import claims

from lb_synthetic import PROVENANCE

REPS = 300
EPOCHS = 40


def _curve(rates: list[float], steps: tuple[float, float] | None = None) -> list[dict[str, Any]]:
    out = []
    for e, r in enumerate(rates):
        ep: dict[str, Any] = {"epoch": e + 1, "success_rate": r, "epsilon": 0.05}
        if steps is not None:
            ep["mean_steps"] = steps[0] + (steps[1] - steps[0]) * e / max(1, len(rates) - 1)
        out.append(ep)
    return out


def _run(
    alg: str,
    map_name: str,
    seed: int,
    final: float,
    *,
    epoch: int = 10,
    never: bool = False,
    length: int | None = 30,
    turns: int | None = 8,
    steps: tuple[float, float] = (3.0, 1.5),
) -> dict[str, Any]:
    agent, sampler = {"dqn": ("dqn", "uniform"), "elastic": ("elastic", "uniform"), "pded": ("elastic", "per_dpp")}[alg]
    cfg = agent_config.build(agent, sampler, overrides={"train.epochs": EPOCHS, "env.map": map_name}).flat()
    rates = [0.0] * EPOCHS if never else [min(1.0, final * (e + 1) / epoch) for e in range(EPOCHS)]
    result = {
        "final_success": 0.0 if never else final,
        "convergence_epoch": 1 if never else epoch,
        "best_path_length": length,
        "best_turns": turns if length is not None else None,
        "curve": _curve(rates, steps if agent == "elastic" else None),
        "wall_s": 10.0,
    }
    return {
        "seed": seed,
        "map": map_name,
        "label": paper.PAPER_ROWS[alg],
        "variant": "",
        "config": cfg,
        "result": result,
        "git_commit": PROVENANCE.git_commit,
        "git_dirty": False,
        "packages": PROVENANCE.packages,
        "machine": PROVENANCE.machine,
        "group_seeds": str(seed),
        "revision": 1,
        "finished_at": 1_800_000_000.0 + seed,
    }


def _page(cells: dict[tuple[str, str], list[dict[str, Any]]], name: str = "paper") -> Any:
    runs = [r for rs in cells.values() for r in rs]
    return build_page(name, {"name": name, "source": f"preset {name}"}, runs, REPS, "x.db")


def _cell(alg: str, m: str, n: int = 10, **kw: Any) -> list[dict[str, Any]]:
    finals = kw.pop("finals", None)
    return [_run(alg, m, s, finals[s] if finals is not None else 0.5 + 0.01 * s, **kw) for s in range(n)]


def _claim_row(lines: list[str], start: str) -> list[str]:
    row = next(ln for ln in lines if ln.startswith(f"| {start}"))
    return [c.strip() for c in row.split("|")[1:-1]]


# -- the rules on per-seed values -------------------------------------------------------


def test_a_single_published_value_is_judged_against_the_central_90_percent_of_seeds() -> None:
    values = np.arange(20, dtype=float)  # 5th and 95th percentiles: 0.95 and 18.05
    assert paper.central_range(values) == pytest.approx((0.95, 18.05))
    assert paper.single_value_verdict(1.0, values) == "consistent"
    assert paper.single_value_verdict(18.0, values) == "consistent"
    assert paper.single_value_verdict(0.5, values) == "inconsistent"
    assert paper.single_value_verdict(18.5, values) == "inconsistent"
    # Not the CI of the IQM: a value far outside that interval but inside the seeds' spread is consistent.
    assert not stats.iqm_ci(values, reps=REPS).contains(2.0) and paper.single_value_verdict(2.0, values) == "consistent"


def test_a_cell_is_at_the_floor_from_80_percent_of_seeds_at_zero() -> None:
    assert paper.at_floor(np.array([0.0] * 16 + [0.3] * 4))
    assert not paper.at_floor(np.array([0.0] * 15 + [0.3] * 5))
    assert not paper.at_floor(np.array([]))


def test_a_seed_that_never_succeeds_converges_never_not_at_epoch_1() -> None:
    never = _run("dqn", "map1", 0, 0.0, never=True)["result"]
    assert never["convergence_epoch"] == 1 and paper.convergence_epoch(never) == math.inf
    assert paper.convergence_epoch(_run("dqn", "map1", 0, 0.4, epoch=12)["result"]) == 12
    # ranked after every finite epoch: PDED (epoch 30 every seed) is before a DQN cell whose one
    # never-succeeding seed would read as epoch 1, the fastest of all.
    x = -np.array([30.0, 30.0, 30.0])
    y = -np.array([40.0, 40.0, math.inf])
    assert paper.ranked_poi(x, y, reps=REPS).point == 1.0
    assert stats.probability_of_improvement(-np.array([30.0] * 3), -np.array([40.0, 40.0, 1.0]), reps=REPS).point < 1


def test_infinite_values_rank_as_ties_among_themselves() -> None:
    inf = math.inf
    poi = paper.ranked_poi(np.array([1.0, inf]), np.array([inf, 0.0]), reps=REPS)
    assert poi.point == pytest.approx((1 + 0 + 0.5 + 1) / 4)


def test_power_counts_equal_the_resampled_probability_of_improvement() -> None:
    """The multinomial form is the bootstrap: P(X > Y) of a sample from counts equals it on the sample itself."""
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=7), rng.normal(size=5)
    cx, cy = rng.multinomial(12, np.full(7, 1 / 7)), rng.multinomial(12, np.full(5, 1 / 5))
    comp = (x[:, None] > y[None, :]) + 0.5 * (x[:, None] == y[None, :])
    direct = stats.probability_of_improvement(np.repeat(x, cx), np.repeat(y, cy), reps=10).point
    assert cx @ comp @ cy / 144 == pytest.approx(direct)


def test_the_seeds_needed_fall_as_the_effect_grows() -> None:
    rng = np.random.default_rng(11)
    x, y = rng.normal(0.5, 0.2, size=20), rng.normal(0.5, 0.2, size=20)
    kw = {"resamples": 100, "reps": 100}
    powers = [paper.power(paper.shifted(x, y, g), y, 20, **kw) for g in (0.0, 0.05, 0.1, 0.2, 0.4)]
    assert powers == sorted(powers) and powers[0] < 0.2 and powers[-1] > 0.95
    needed = [paper.seeds_for_power(x, y, g, **kw) for g in (0.0, 0.05, 0.1, 0.2, 0.4)]
    assert needed[0] is None  # no effect: no seed count resolves it
    finite = [n for n in needed if n is not None]
    assert finite == sorted(finite, reverse=True) and finite[-1] == 10


def test_a_shift_keeps_never_and_moves_the_median_by_the_gap() -> None:
    x, y = np.array([1.0, 2.0, 3.0, -math.inf]), np.array([5.0, 6.0, 7.0])
    moved = paper.shifted(x, y, 2.0)
    assert moved[-1] == -math.inf and np.median(moved[:3]) == 8.0


# -- what the paper states --------------------------------------------------------------


def test_the_claims_are_what_the_paper_states() -> None:
    orders = paper.paper_orderings()
    success = [o for o in orders if o.measure == "final_success"]
    assert len(success) == 8  # every pair of the three maps but Map 3's Elastic DQN vs PDED (64.3 vs 64.2)
    assert not any(o.first == ("map3", "elastic") and o.second == ("map3", "pded") for o in success)
    assert all(o.gap is not None and o.gap >= 0.01 - 1e-9 for o in success)
    conv = [o for o in orders if o.measure == "convergence_epoch"]
    assert len(conv) == 6 and all(o.first[1] == "pded" for o in conv)
    assert {(o.first, o.second, o.gap) for o in orders if o.measure == "best_turns"} == {
        (("map3", "pded"), ("map3", "dqn"), 8),
        (("map3", "pded"), ("map3", "elastic"), 7),
        (("map1", "dqn"), ("map1", "elastic"), 4),
        (("map2", "dqn"), ("map2", "elastic"), 5),
        (("map1", "pded"), ("map1", "elastic"), 3),
        (("map2", "pded"), ("map2", "elastic"), 5),
    }
    assert len(orders) == 8 + 6 + 6 + 6 + 2 + 2 + 6


# -- the section ------------------------------------------------------------------------


@pytest.fixture(autouse=True)
def _quick_power(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """A page's power estimates with few resamples (the tests of the estimate itself set their own)."""
    monkeypatch.setattr(paper, "POWER_RESAMPLES", 40)
    monkeypatch.setattr(paper, "POWER_REPS", 40)


def _three_maps(**over: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    cells = {(m, a): _cell(a, m) for m in ("map1", "map2", "map3") for a in ("dqn", "elastic", "pded")}
    cells.update({tuple(k.split("_")): v for k, v in over.items()})  # type: ignore[misc]
    return cells


def test_a_floor_cell_leaves_its_orderings_unscored(tmp_path: Path) -> None:
    floor = _cell("elastic", "map1", finals=[0.0] * 8 + [0.2, 0.3])
    lines = claims.section(_page(_three_maps(map1_elastic=floor)), FigureDir(tmp_path, "f"))
    row = _claim_row(lines, "Map 1: PDED > Elastic DQN final success")
    assert row[5] == "floor: not informative (Map 1 Elastic DQN)" and row[6] == ""
    assert _claim_row(lines, "Map 1: Elastic DQN more turns than DQN")[5].startswith("floor")
    assert _claim_row(lines, "Map 1: PDED > DQN final success")[5].startswith("**")  # scored: no floor cell
    assert _claim_row(lines, "Map 1: Elastic DQN final success")[5] == "**inconsistent** (floor cell)"
    tally = next(ln for ln in lines if ln.startswith("**Tally**"))
    assert "Floor cells: Map 1 Elastic DQN." in tally


def test_never_converging_seeds_are_counted_and_rank_last(tmp_path: Path) -> None:
    dqn = _cell("dqn", "map2", n=8, epoch=5) + [_run("dqn", "map2", s, 0.0, never=True) for s in (8, 9)]
    pded = _cell("pded", "map2", epoch=30)
    lines = claims.section(_page(_three_maps(map2_dqn=dqn, map2_pded=pded)), FigureDir(tmp_path, "f"))
    row = _claim_row(lines, "Map 2: PDED converges before DQN")
    assert "(never 2/10)" in row[4]
    # 8 of DQN's seeds converge at 5 (before PDED's 30), 2 never: P(PDED first) = 2/10, not 0.
    assert row[4].startswith("P = 0.20")


def test_the_verdicts_and_the_power_column(tmp_path: Path) -> None:
    clear = _cell("pded", "map3", finals=[0.9] * 10)
    low = _cell("dqn", "map3", finals=[0.1 + 0.01 * s for s in range(10)])
    lines = claims.section(_page(_three_maps(map3_pded=clear, map3_dqn=low)), FigureDir(tmp_path, "f"))
    assert _claim_row(lines, "Map 3: PDED > DQN final success")[5] == "**supported**"
    same = _claim_row(lines, "Map 2: PDED > DQN final success")  # identical cells: P = 0.5
    assert same[5] == "**inconclusive**" and (same[6] == "> 160" or same[6].isdigit())
    assert _claim_row(lines, "Map 1: Elastic DQN rises more slowly than DQN early")[6] in (
        "",
        "the paper gives no size",
    )
    step = _claim_row(lines, "Map 1: Elastic DQN's elastic step is large early and decreases")
    assert step[5] == "**supported**"  # every seed's step falls from 3.0 to 1.5


def test_paths_stand_beside_the_oracle_and_the_reward_optimal_ceiling(tmp_path: Path) -> None:
    lines = claims.section(_page(_three_maps()), FigureDir(tmp_path, "f"))
    text = "\n".join(lines)
    maze = envs.load_map("map2")
    sol, opt = envs.solve(maze), envs.reward_optimal(maze, 0.9, epsilon=0.05, steps=100)
    assert f"|  | oracle: shortest path |  | {sol.length} | {sol.turns} |" in text
    assert f"ceiling {100 * opt.success_with_exploration:.1f}% (epsilon 0.05, 100 moves)" in text
    assert text.count("oracle: reward-optimal, gamma 0.9 (") == 3


def test_the_rules_come_before_the_claims_and_the_paper_page_shows_them(tmp_path: Path) -> None:
    page = _page(_three_maps())
    assert "claims" in page_sections(page) and "vs_paper" not in page_sections(page)
    old = _page(_three_maps(), name="paper-v0")
    assert "vs_paper" in page_sections(old) and "claims" not in page_sections(old)
    text = render_page(page, tmp_path).read_text()
    assert text.index("### Rules (fixed before the run)") < text.index("### Claims") < text.index("### Best paths")
    assert "## Paper vs this suite" not in text and "[`leaderboards/data/paper.csv`](data/paper.csv)" in text


def test_the_section_says_nothing_without_paper_cells(tmp_path: Path) -> None:
    assert claims.section(build_page("paper", {}, [], REPS), FigureDir(tmp_path, "f")) == []


def test_a_store_with_the_paper_experiment_gets_the_claims_page(tmp_path: Path) -> None:
    """Through the store, as ``perdpp leaderboard`` makes it: the run's finish times give the grid's wall time."""
    from perdpp.bench.leaderboard import write_leaderboards
    from perdpp.bench.store import Store

    from lb_synthetic import ROWS, _record, commit_cells, single_result

    rng = np.random.default_rng(5)
    cells, results = [], []
    for m in ("map1", "map2", "map3"):
        for agent, sampler, label in ROWS:
            for seed in range(3):
                rec, flat = _record(agent, sampler, label, m, seed, {})
                cells.append(rec)
                results.append(single_result(rng, agent, sampler, m, seed, flat, heldout=False))
    with Store(tmp_path / "s.db") as st:
        st.register_experiment(
            "paper", cells, source="preset paper", description="d", protocol="p", spec={"name": "paper"}
        )
        commit_cells(st, cells, results, frozenset())
        files = write_leaderboards(st, tmp_path / "lb", reps=REPS, store_label="s.db")
    text = (tmp_path / "lb" / "paper.md").read_text()
    assert [f.name for f in files] == ["paper.md", "paper.csv", "index.md"]
    assert "- **Made by:** `perdpp bench --preset paper`" in text and "Grid wall time: " in text
    assert "### Claims" in text and "## Paper vs this suite" not in text
