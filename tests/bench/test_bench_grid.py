"""Grid expansion from flags, TOML files and presets."""

from __future__ import annotations

from pathlib import Path

import pytest

from perdpp.bench.grid import (
    GridError,
    GridSpec,
    expand,
    expand_maps,
    load_file,
    load_preset,
    merge_flags,
    parse_toml,
    preset_names,
)


def test_cross_product_from_flags() -> None:
    spec = merge_flags(GridSpec(), agents="dqn,elastic", samplers="uniform,per", maps="map1,map2", seeds="0-2")
    exp = expand(spec)
    assert len(exp.cells) == 2 * 2 * 2 * 3
    combos = {(c.agent, c.sampler, c.map) for c in exp.cells}
    assert ("elastic", "per", "map2") in combos and ("dqn", "uniform", "map1") in combos
    # Seeds of one config share its hash; cell keys are hash:seed and unique.
    assert len({c.key for c in exp.cells}) == len(exp.cells)
    groups = exp.groups()
    assert len(groups) == 8 and all(g.seeds == [0, 1, 2] for g in groups)


def test_runs_pairs_use_default_sampler_and_dedupe() -> None:
    spec = merge_flags(GridSpec(), runs="dqn:uniform,elastic,dqn", maps="map1", seeds="0,3")
    exp = expand(spec)
    # "dqn" with its default sampler is dqn:uniform again: one config, not two.
    assert [(c.agent, c.sampler, c.seed) for c in exp.cells] == [
        ("dqn", "uniform", 0),
        ("dqn", "uniform", 3),
        ("elastic", "uniform", 0),
        ("elastic", "uniform", 3),
    ]
    assert exp.cells[0].label == "dqn+uniform"


def test_set_overrides_enter_config_and_hash() -> None:
    a = expand(merge_flags(GridSpec(), runs="dqn", sets=["train.epochs=7"]))
    b = expand(merge_flags(GridSpec(), runs="dqn", sets=["train.epochs=8"]))
    assert a.cells[0].config["train.epochs"] == 7
    assert a.cells[0].config_hash != b.cells[0].config_hash


def test_group_size_splits_lockstep_groups() -> None:
    spec = merge_flags(GridSpec(), runs="dqn", seeds="0-4")
    spec.group_size = 2
    assert [g.seeds for g in expand(spec).groups()] == [[0, 1], [2, 3], [4]]


def test_toml_file_with_sweep_and_nested_set(tmp_path: Path) -> None:
    f = tmp_path / "exp.toml"
    f.write_text(
        'name = "mine"\nagents = ["elastic"]\nsamplers = ["uniform"]\nmaps = ["map1", "map3"]\n'
        'seeds = [0, 1]\n[set.train]\nepochs = 3\n[sweep]\n"elastic.rule" = ["table", "section"]\n'
    )
    spec = load_file(f)
    assert spec.name == "mine" and spec.set == {"train.epochs": 3}
    exp = expand(spec)
    assert len(exp.cells) == 1 * 2 * 2 * 2
    assert {c.variant for c in exp.cells} == {"elastic.rule=table", "elastic.rule=section"}
    assert {c.config["elastic.rule"] for c in exp.cells} == {"table", "section"}
    assert all(c.config["train.epochs"] == 3 for c in exp.cells)


def test_flags_override_preset() -> None:
    base = load_preset("paper")
    spec = merge_flags(base, runs="dqn:uniform", maps="map2", seeds="0-1", sets=["train.epochs=3"])
    exp = expand(spec)
    assert exp.name == "paper" and len(exp.cells) == 2
    assert exp.cells[0].config["train.epochs"] == 3


def test_presets_ship_and_parse() -> None:
    names = preset_names()
    assert {"paper", "samplers", "elastic", "generated", "quick"} <= set(names)
    paper = load_preset("paper")
    assert paper.maps == ["map1", "map2", "map3"] and paper.seeds == "0-19"
    assert paper.runs == ["dqn:uniform", "elastic:uniform", "pded"]
    gen = load_preset("generated")
    assert gen.eval_maps and not set(expand_maps(gen.maps)) & set(expand_maps(gen.eval_maps))


def test_map_ranges_expand() -> None:
    assert expand_maps(["sparse16@0-2", "map1"]) == ["sparse16@0", "sparse16@1", "sparse16@2", "map1"]
    with pytest.raises(GridError):
        expand_maps(["sparse16@3-1"])


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        (GridSpec(agents=["nope"]), r"unknown agent 'nope' \(valid: .*dqn.*\)"),
        (GridSpec(agents=["dqn"], samplers=["nope"]), r"unknown sampler 'nope' \(valid: .*uniform.*\)"),
        (GridSpec(maps=["nomap"]), r"map 'nomap'"),
        (GridSpec(seeds="5-3"), r"seeds"),
        (GridSpec(set={"train.epochs": 0}), r"train\.epochs"),
        (GridSpec(set={"nonsense.key": 1}), r"nonsense\.key"),
        (GridSpec(set={"env.map": "map2"}), r"env\.map: give maps with --maps"),
    ],
)
def test_bad_specs_raise_one_line(spec: GridSpec, match: str) -> None:
    with pytest.raises(GridError, match=match) as info:
        expand(spec)
    assert "\n" not in str(info.value)


def test_invalid_toml_names_file_and_line() -> None:
    with pytest.raises(GridError, match=r"x\.toml: invalid TOML: .*line 2"):
        parse_toml('name = "a"\nseeds = = 3\n', "x.toml")
    with pytest.raises(GridError, match="unknown field 'agnets'"):
        parse_toml('agnets = ["dqn"]\n', "y.toml")
    with pytest.raises(GridError, match="unknown preset 'nope'.*paper"):
        load_preset("nope")


def test_run_with_its_own_overrides() -> None:
    spec = GridSpec(
        name="x",
        runs=["nstep:uniform agent.n_step=2", "nstep:uniform", "dqn:uniform"],
        maps=["map1"],
        seeds="0",
        set={"train.epochs": 2},
    )
    cells = expand(spec).cells
    by_variant = {c.variant: c for c in cells}
    assert by_variant["agent.n_step=2"].config["agent.n_step"] == 2
    assert by_variant[""].config["agent.n_step"] == 3 and len(cells) == 3
    with pytest.raises(GridError, match="KEY=VALUE"):
        expand(GridSpec(name="x", runs=["nstep:uniform n_step"], maps=["map1"], seeds="0"))
    with pytest.raises(GridError, match="env.map"):
        expand(GridSpec(name="x", runs=["dqn env.map=map2"], maps=["map1"], seeds="0"))


@pytest.mark.parametrize(
    ("page", "words"),
    [
        ("sections = ['crossing', 'nope']", "page.sections: unknown section 'nope' (valid: crossing,"),
        ("layout = 'fancy'", "page.layout: unknown layout 'fancy' (valid: default, elastic-rule)"),
        (
            "colour = 'red'",
            "page: unknown field 'colour' (valid: sections, replace, layout, primary, second, reference)",
        ),
        ("primary = { x = 'per' }", "page.primary.y must be a sampler name"),
        ("second = { x = 'per_dpp', y = 'elastic:uniform' }", "page.second.y must be a sampler name like x"),
        ("second = { x = 'elastic:per_dpp', y = 'per' }", "page.second.y must be a combination step:sampler like x"),
        ("primary = { x = 'a', y = 'b', why = 'c' }", "page.primary: unknown field 'why' (valid: x, y, question)"),
    ],
)
def test_a_bad_page_table_is_one_line_naming_the_field(page: str, words: str) -> None:
    from perdpp.bench.grid import GridError, parse_toml

    with pytest.raises(GridError) as err:
        parse_toml(f"runs = ['dqn']\n[page]\n{page}\n", "x.toml")
    assert str(err.value).startswith("x.toml: page") and words in str(err.value) and "\n" not in str(err.value)


def test_every_preset_page_table_reads() -> None:
    from perdpp.bench.grid import load_preset, preset_names

    pages = {name: load_preset(name).page for name in preset_names()}
    assert pages["paper"] == {"replace": {"vs_paper": "claims"}} and pages["elastic"] == {"layout": "elastic-rule"}
    assert pages["replay-paper-maps"]["primary"]["x"] == "per_dpp[paper]" and pages["quick"] == {}
