"""Leaderboard sections, each on a small synthetic page (no training), and whole pages against their snapshot."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from perdpp.agents import config as agent_config
from perdpp.bench.leaderboard import FigureDir, Page, UnknownMetric, build_page, sections, write_leaderboards
from perdpp.bench.leaderboard.format import mean_std, nanmean
from perdpp.bench.leaderboard.multi_page import render
from perdpp.bench.leaderboard.multi_tables import group_rows, map_tables
from perdpp.bench.leaderboard.sections import vs_paper
from perdpp.bench.revision import RESULTS_REVISION
from perdpp.bench.store import Store

from lb_synthetic import PROVENANCE, ROWS, build, multi_result, single_result

SNAPSHOTS = Path(__file__).parent / "data" / "leaderboard"
REPS = 300


def _masked(text: str) -> str:
    """A page with its generation time masked (the only line that differs between two renders)."""
    return re.sub(r"^(- \*\*Generated:\*\*|Generated) [0-9-]+ [0-9:]+ UTC", r"\1 <time>", text, flags=re.M)


def _run(result: dict[str, Any], label: str, variant: str = "", revision: int = 1) -> dict[str, Any]:
    """A run as ``Store.runs(experiment)`` returns it."""
    return {
        "seed": result["seed"],
        "map": result["map"],
        "label": label,
        "variant": variant,
        "config": result["config"],
        "result": result,
        "git_commit": PROVENANCE.git_commit,
        "git_dirty": False,
        "packages": PROVENANCE.packages,
        "machine": PROVENANCE.machine,
        "group_seeds": str(result["seed"]),
        "revision": revision,
    }


def _flat(agent: str, sampler: str, map_name: str, **overrides: Any) -> dict[str, Any]:
    return agent_config.build(agent, sampler, overrides={"train.epochs": 6, "env.map": map_name, **overrides}).flat()


def small_page(
    *, maps: tuple[str, ...] = ("map1", "map3"), seeds: int = 3, multi: bool = True, meta: dict[str, Any] | None = None
) -> Page:
    rng = np.random.default_rng(7)
    runs = []
    for m in maps:
        for agent, sampler, label in ROWS:
            for s in range(seeds):
                runs.append(_run(single_result(rng, agent, sampler, m, s, _flat(agent, sampler, m)), label))
    if multi:
        for agent, sampler, label in (ROWS[0], ROWS[2]):
            for s in range(seeds):
                flat = _flat(agent, sampler, "multi_pair", **{"env.kind": "multi"})
                runs.append(_run(multi_result(rng, agent, sampler, s, flat), label))
    return build_page("small", meta or {"name": "small", "description": "d", "protocol": "p"}, runs, REPS, "x.db")


@pytest.fixture
def figs(tmp_path: Path) -> FigureDir:
    return FigureDir(tmp_path, "small_figures")


def _png(path: Path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# -- the page model ---------------------------------------------------------------


def test_an_unknown_metric_raises_and_an_older_runs_missing_field_reads_nan() -> None:
    page = small_page(multi=False)
    row = page.row("map1", "pded")
    with pytest.raises(UnknownMetric, match="unknown metric 'final_sucess'"):
        row.values("final_sucess")
    del row.runs[0]["result"]["steps_per_s"]  # a run stored before the field existed
    vals = row.values("steps_per_s")
    assert np.isnan(vals[0]) and not np.isnan(vals[1:]).any()


def test_rows_keep_grid_order_and_multi_runs_are_apart() -> None:
    page = small_page()
    assert page.maps == ["map1", "map3"]
    assert [r.name for r in page.rows["map1"]] == ["dqn+uniform", "elastic+uniform", "pded"]
    assert len(page.multi) == 6 and all(r["config"]["env.kind"] == "multi" for r in page.multi)
    assert page.matrix("pded", "final_success", page.maps).shape == (3, 2)


def test_every_section_in_the_page_order_resolves() -> None:
    order = sections.page_order()
    assert order[0] == "header" and order[-3:] == ["multi_maps", "multi_seeds", "gym_tasks"]
    for name in order:
        assert callable(sections.get(name))
    with pytest.raises(KeyError, match="no leaderboard section 'nope'.*vs_paper"):
        sections.get("nope")


@pytest.mark.parametrize("name", [n for n in sections.page_order() if n != "header"])
def test_a_section_has_nothing_to_say_about_an_empty_page(name: str, figs: FigureDir) -> None:
    empty = build_page("empty", {"name": "empty"}, [], REPS)
    assert sections.get(name)(empty, figs) == []


# -- each section ------------------------------------------------------------------


def test_header_names_provenance_revision_and_config(figs: FigureDir) -> None:
    lines = sections.get("header")(small_page(), figs)
    text = "\n".join(lines)
    assert lines[0] == "# Leaderboard: small"
    assert "- **Commit:** `0123456789` (24 runs)" in text and "- **Results revision:** 1" in text
    assert "- **Seeds:** 0-2 (3 per cell" in text and "- **Protocol:** p" in text
    assert "Varies between rows: " in text and "`env.kind`" in text
    empty = sections.get("header")(build_page("e", {}, [], REPS), figs)
    assert "- **Results revision:** none" in empty and empty[-2].startswith("No finished runs yet")


def test_config_block_reads_a_key_an_older_run_lacks_as_its_default(figs: FigureDir) -> None:
    page = small_page(multi=False)
    for r in page.runs[:4]:
        r["config"] = {k: v for k, v in r["config"].items() if k != "env.placement_seed"}
    text = "\n".join(sections.get("header")(page, figs))
    assert "- `env.placement_seed` = `0`" in text
    page.runs[0]["config"]["env.placement_seed"] = 5
    assert "`env.placement_seed`" in "\n".join(sections.get("header")(page, figs)).split("Varies between rows: ")[1]


def test_header_warns_when_revisions_mix(figs: FigureDir, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("perdpp.bench.revision.RESULTS_REVISION", 2)
    page = small_page(multi=False)
    text = "\n".join(sections.get("header")(page, figs))
    assert "- **Results revision:** 1 (this code is at revision 2" in text
    for r in page.runs[:5]:
        r["revision"] = 2
    text = "\n".join(sections.get("header")(page, figs))
    assert "- **Results revision:** 1 (13 runs), 2 (5 runs)" in text
    assert "- **Warning:** these results mix 2 results revisions" in text


def test_vs_paper_judges_each_value_and_ordering(figs: FigureDir) -> None:
    page = small_page(multi=False)
    lines, counts = vs_paper.compare(page)
    text = "\n".join(lines)
    assert lines[0] == "## Paper vs this suite" and "| Map 1 (map1) | DQN | final success % | 51.9 |" in text
    # Per map and algorithm: one success verdict, one convergence "not comparable", length and turns.
    assert counts["not comparable"] >= 6
    assert sum(counts.get(v, 0) for v in ("supported", "contradicted", "inconclusive")) == 2 * 3
    assert "does not run the paper protocol" in text and "**What this means.**" in text
    assert vs_paper.section(small_page(maps=("map1",), multi=False), figs)[0] == "## Paper vs this suite"
    assert vs_paper.section(small_page(maps=("sparse16@1",), multi=False), figs) == []  # not a paper map


def test_maps_section_tables_and_figures(figs: FigureDir) -> None:
    text = "\n".join(sections.get("maps")(small_page(), figs))
    assert "## Map 1 (map1)" in text and "## Map 3 (map3)" in text
    assert re.search(r"^\| pded \| 3 \| [\d.]+ \[[\d.]+, [\d.]+\] \| [\d.]+ \+- [\d.]+ \|", text, flags=re.M)
    assert "![success-rate curves on map1](small_figures/curves_map1.png)" in text
    assert _png(figs.path / "curves_map1.png") and _png(figs.path / "paths_map3.png")


def test_improvement_compares_pded_with_both_rivals_per_map_and_overall(figs: FigureDir) -> None:
    text = "\n".join(sections.get("improvement")(small_page(), figs))
    assert text.count("pded vs dqn+uniform") == 3 and text.count("pded vs elastic+uniform") == 3
    assert "| all maps |" in text


def test_sweep_reads_the_spec_and_matches_rows_by_config(figs: FigureDir) -> None:
    rng = np.random.default_rng(3)
    runs = []
    for rule, score in (("table", 0.2), ("section", 0.7)):
        for s in range(3):
            res = single_result(
                rng, "elastic", "uniform", "map1", s, _flat("elastic", "uniform", "map1", **{"elastic.rule": rule})
            )
            res["final_success"] = score + s / 100
            runs.append(_run(res, "elastic+uniform", f"elastic.rule={rule}"))
    meta = {"spec_json": '{"sweep": {"elastic.rule": ["table", "section"]}}'}
    text = "\n".join(sections.get("sweep")(build_page("s", meta, runs, REPS), figs))
    assert "| `elastic.rule`: section vs table | elastic+uniform | - | 1.00 [1.00, 1.00] | supported |" in text


def test_aggregate_over_maps_with_profiles(figs: FigureDir) -> None:
    text = "\n".join(sections.get("aggregate")(small_page(), figs))
    assert "## Aggregate over 2 maps" in text and text.count("\n| ") >= 4
    assert _png(figs.path / "profile.png")


def test_elastic_section_pools_the_elastic_rows_histograms(figs: FigureDir) -> None:
    page = small_page(multi=False)
    text = "\n".join(sections.get("elastic")(page, figs))
    total = sum(sum(r["result"]["d_hist"]) for r in page.runs if r["config"]["agent.name"] == "elastic")
    rows = [ln for ln in text.splitlines() if ln.startswith("| elastic+uniform") or ln.startswith("| pded")]
    assert len(rows) == 2 and sum(int(ln.split("|")[-2]) for ln in rows) == total
    assert "dqn+uniform" not in text and _png(figs.path / "d_hist.png")


def test_heldout_section_counts_runs_and_names_the_maps(figs: FigureDir) -> None:
    text = "\n".join(sections.get("heldout")(small_page(), figs))
    assert "2 held-out maps it never trained on (sparse16@1, sparse16@2)" in text
    assert "| pded | 6 |" in text


def test_seed_appendix_lists_every_single_agent_seed(figs: FigureDir) -> None:
    text = "\n".join(sections.get("seeds")(small_page(), figs))
    assert len(re.findall(r"^\| map[13] \|", text, flags=re.M)) == 18 and "multi_pair" not in text


def test_multi_sections_table_per_task_and_every_seed(figs: FigureDir) -> None:
    page = small_page()
    text = "\n".join(sections.get("multi_maps")(page, figs))
    assert "## Multi-agent maze" in text and "### multi_pair (2 agents)" in text
    assert "| pded vs dqn+uniform |" in text and _png(figs.path / "multi_curves_multi_pair.png")
    seeds = "\n".join(sections.get("multi_seeds")(page, figs))
    assert seeds.startswith("### Every seed (multi-agent)") and seeds.count("| multi_pair |") == 6


def test_multi_tables_leave_a_missing_value_out_of_means_as_the_single_tables_do() -> None:
    """A seed without a value (None) is left out of the mean +- std and the means (not ``nan +- nan``); the
    IQM interval, a statistic over every seed, still shows that one is missing, as on the single-agent tables."""
    rng = np.random.default_rng(5)
    flat = _flat("dqn", "uniform", "multi_pair", **{"env.kind": "multi"})
    results = [multi_result(rng, "dqn", "uniform", s, flat) for s in range(3)]
    results[0]["final_agent_success"] = None
    results[1]["final_joint_success"] = None
    row = next(ln for ln in map_tables(group_rows(results), REPS) if ln.startswith("| dqn+uniform"))
    cells = [c.strip() for c in row.split("|")[1:-1]]
    joint = [r["final_joint_success"] for r in results]
    assert (
        cells[3]
        == mean_std(np.array(joint, dtype=float), 100)
        == f"{100 * np.mean([joint[0], joint[2]]):.1f} +- {100 * np.std([joint[0], joint[2]], ddof=1):.1f}"
    )
    assert cells[4] == f"{100 * np.mean([r['final_agent_success'] for r in results[1:]]):.1f}"
    assert cells[2] == "nan [nan, nan]" and "nan" not in "".join(cells[3:])
    assert nanmean([None, None], 1) == "n/a" and mean_std([float("nan")]) == "n/a"


def test_stand_alone_multi_page_records_the_revision() -> None:
    rng = np.random.default_rng(5)
    flat = _flat("pded", "per_dpp", "multi_pair", **{"env.kind": "multi"})
    page = render([multi_result(rng, "elastic", "per_dpp", s, flat) for s in range(2)], reps=REPS)
    assert f"- **Results revision:** {RESULTS_REVISION}" in page and "## multi_pair (2 agents)" in page


# -- whole pages -------------------------------------------------------------------


def test_pages_of_the_synthetic_store_match_their_snapshots(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The pages of the synthetic store, exactly (their generation time aside), rendered at results revision 1.

    To accept an intended change of the pages: render the store of ``lb_synthetic.build`` with
    ``write_leaderboards(store, out, reps=300, store_label="synthetic.db")`` and copy the pages here.
    """
    monkeypatch.setattr("perdpp.bench.revision.RESULTS_REVISION", 1)
    with Store(build(tmp_path / "s.db")) as st:
        files = write_leaderboards(st, tmp_path / "lb", reps=REPS, store_label="synthetic.db")
    pages = [f for f in files if f.suffix == ".md"]
    assert sorted(f.name for f in pages) == ["empty.md", "index.md", "paperlike.md", "sweepy.md"]
    data = sorted(f.name for f in files if f.suffix != ".md")
    assert data == ["empty.csv", "paperlike.csv", "sweepy.csv"]
    for f in pages:
        assert _masked(f.read_text()) == (SNAPSHOTS / f.name).read_text(), f.name
    figures = sorted(p.name for p in (tmp_path / "lb" / "paperlike_figures").iterdir())
    assert figures == [
        "curves_map1.png",
        "curves_map3.png",
        "d_hist.png",
        "multi_curves_multi_pair.png",
        "paths_map1.png",
        "paths_map3.png",
        "profile.png",
    ]


def test_both_versions_of_a_paper_map_are_compared_with_the_paper() -> None:
    from perdpp.bench.leaderboard.format import map_title
    from perdpp.bench.leaderboard.paper import paper_map

    assert [paper_map(m) for m in ("map1", "map2-v0", "map3-v1", "sparse16@3", "map4")] == [
        "map1",
        "map2",
        "map3",
        None,
        None,
    ]
    assert map_title("map2-v0") == "Map 2 (map2-v0)" and map_title("map1") == "Map 1 (map1)"


def test_header_states_the_commands_that_remake_the_page_and_one_cell() -> None:
    from perdpp.bench.leaderboard.sections.header import bench_command, cell_command

    preset = {"name": "paper-v0", "source": "preset paper-v0", "spec_json": "{}"}
    assert bench_command(preset) == "perdpp bench --preset paper-v0"
    flags = {
        "name": "h",
        "source": "flags",
        "spec_json": '{"runs": ["pded"], "maps": ["map1-v0", "map2"], "seeds": "10-14", "set": {"train.epochs": "30"}}',
    }
    assert bench_command(flags) == (
        "perdpp bench --runs pded --maps map1-v0,map2 --seeds 10-14 --set train.epochs=30 --experiment h"
    )
    from perdpp.agents.config import build

    cfg = build("pded", None, {"train.epochs": 30, "env.map": "map3-v0"}).flat()
    cmd = cell_command({"config": cfg, "agent": "pded", "seed": 12})
    assert cmd == "perdpp train --agent pded --sampler per_dpp --map map3-v0 --seeds 12 --set train.epochs=30 --json"


def test_header_counts_runs_per_machine_when_a_page_mixes_cpu_models(figs: FigureDir) -> None:
    page = small_page(multi=False)
    for r in page.all_runs[:5]:
        r["machine"] = {**r["machine"], "cpu": "Other CPU"}
    text = "\n".join(sections.get("header")(page, figs))
    line = next(x for x in text.splitlines() if x.startswith("- **Machine:**"))
    assert "Other CPU, " in line and "(5 runs)" in line and f"({len(page.all_runs) - 5} runs)" in line
    single = "\n".join(sections.get("header")(small_page(multi=False), figs))
    assert "runs)" not in next(x for x in single.splitlines() if x.startswith("- **Machine:**"))


def test_the_index_keeps_pages_made_from_another_store(tmp_path: Path) -> None:
    out = tmp_path / "lb"
    out.mkdir()
    (out / "older.md").write_text("# Leaderboard: older\n")
    (out / "index.md").write_text(
        "| experiment | what | cells done | commits |\n|---|---|---|---|\n"
        "| [older](older.md) | an older grid | 9/9 | `abcdef12` |\n"
        "| [gone](gone.md) | its page was deleted | 1/1 | `abcdef12` |\n"
    )
    with Store(build(tmp_path / "s.db")) as store:
        write_leaderboards(store, out, experiments=["empty"], reps=REPS, store_label="s.db")
    index = (out / "index.md").read_text()
    assert "| [older](older.md) | an older grid | 9/9 | `abcdef12` |" in index and "gone.md" not in index
    assert "[empty](empty.md)" in index


def test_one_cell_line_says_any_cpu_only_where_every_run_is_of_a_portable_revision(figs: FigureDir) -> None:
    from perdpp.bench.revision import PORTABLE_FROM

    def one_cell(page: object) -> str:
        text = "\n".join(sections.get("header")(page, figs))
        return next(x for x in text.splitlines() if x.startswith("- **One cell alone:**"))

    page = small_page(multi=False)
    for r in page.all_runs:
        r["revision"] = PORTABLE_FROM
    assert one_cell(page).endswith("(the same numbers on any x86-64 CPU)")
    page.all_runs[0]["revision"] = PORTABLE_FROM - 1
    assert "the same CPU model only" in one_cell(page)


def test_page_file_names_are_bounded_and_distinct() -> None:
    from perdpp.bench.leaderboard.format import SLUG_MAX, slug

    assert slug("replay-paper-maps") == "replay-paper-maps" and slug("a b/c") == "a_b_c"
    long_a, long_b = "x" * 300, "x" * 299 + "y"
    assert len(slug(long_a)) <= SLUG_MAX and len(slug(long_a).encode()) < 200
    assert slug(long_a) != slug(long_b) and slug(long_a) == slug(long_a)
    assert slug("é" * 90) == "_"  # non-ASCII runs become one _
