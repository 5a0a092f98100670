"""Sizes and values past what a run can hold are refused when the run is planned (one line, exit 2)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

BENCH = ["bench", "--runs", "dqn", "--maps", "map1", "--quiet"]


@pytest.mark.parametrize(
    "argv, message",
    [
        ([*BENCH, "--seeds", "0", "--set", "sampler.capacity=1000000000000"], "needs"),
        ([*BENCH, "--seeds", "0-1", "--set", "agent.hidden=100000000"], "needs"),
        ([*BENCH, "--seeds", "0-1000000000"], "at most 100000 seeds"),
        ([*BENCH, "--seeds", "99999999999999999999"], "at most 2147483647"),
        ([*BENCH, "--seeds", "0", "--lease-s", "nan"], "--lease-s"),
        ([*BENCH, "--seeds", "0", "--lease-s", "inf"], "--lease-s"),
        ([*BENCH, "--seeds", "0", "--set", "train.epochs=99999999999999999999"], "train.epochs"),
        ([*BENCH, "--seeds", "0", "--set", "agent.lr=nan"], "agent.lr"),
        (["train", "--agent", "dqn", "--seeds", "0-1000000000"], "at most 100000 seeds"),
        (["train", "--agent", "dqn", "--seeds", "0", "--set", "agent.hidden=100000000"], "needs"),
        (["train", "--agent", "dqn", "--seeds", "0", "--set", "sampler.capacity=1000000000000"], "needs"),
        (["train", "--agent", "dqn", "--seeds", "99999999999999999999"], "at most 2147483647"),
        (["tune", "--agent", "pded", "--seeds", "0-1000000000"], "at most 100000 seeds"),
        (["tune", "--agent", "pded", "--seeds", "0", "--set", "sampler.capacity=1000000000000"], "needs"),
    ],
)
def test_out_of_bounds_is_refused_at_planning(argv: list[str], message: str, tmp_path: Path, capsys, cli) -> None:
    extra = {"bench": ["--store", str(tmp_path / "s.db")], "tune": ["--storage", str(tmp_path / "t.log")]}
    t0 = time.monotonic()
    code, _, err = cli(*argv, *extra.get(argv[0], []), capsys=capsys)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err
    assert time.monotonic() - t0 < 20  # refused, not attempted
    assert not (tmp_path / "s.db").exists() and not (tmp_path / "t.log").exists()


def test_toml_values_past_the_limits(tmp_path: Path, capsys, cli) -> None:
    f = tmp_path / "big.toml"
    f.write_text('runs = ["dqn"]\nmaps = ["map1"]\nseeds = "0"\n[set]\n"train.epochs" = 99999999999999999999\n')
    code, _, err = cli("bench", "--config", str(f), "--store", str(tmp_path / "s.db"), capsys=capsys)
    assert code == 2 and "train.epochs" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "s.db").exists()


def test_memory_message_names_the_need_and_the_limit(capsys, cli, tmp_path: Path) -> None:
    code, _, err = cli(
        *BENCH,
        "--seeds",
        "0",
        "--set",
        "sampler.capacity=1000000000000",
        "--store",
        str(tmp_path / "s.db"),
        capsys=capsys,
    )
    assert code == 2
    assert "sampler.capacity" in err and "TiB" in err and "memory here" in err, err


def test_a_grid_too_large_to_plan_is_one_line_before_anything_is_built() -> None:
    from perdpp.bench.grid import GridError, GridSpec, expand, expand_maps, variants
    from perdpp.bench.limits import MAX_CELLS, MAX_MAPS, MAX_VARIANTS

    with pytest.raises(GridError, match=f"makes more than {MAX_MAPS} maps in one grid"):
        expand_maps(["sparse16@0-100000000"])  # counted, not built: returns at once
    assert len(expand_maps([f"sparse16@0-{MAX_MAPS - 1}"])) == MAX_MAPS
    with pytest.raises(GridError, match=f"sweep: 1000000 variants .*; at most {MAX_VARIANTS}"):
        variants({f"k{i}": list(range(10)) for i in range(6)})
    spec = GridSpec(runs=["dqn", "elastic"], maps=[f"sparse16@0-{MAX_MAPS - 1}"], seeds="0-99")
    with pytest.raises(GridError, match=f"the grid has {2 * MAX_MAPS * 100} cells .*; at most {MAX_CELLS}"):
        expand(spec)  # refused before any of the 10000 maps is read


def test_candidate_multiple_is_bounded() -> None:
    from perdpp.agents.config import build

    with pytest.raises(
        ValueError, match=r"sampler.candidate_multiple: bad value '100000' \(expected int in \[1, 64\]\)"
    ):
        build("pded", None, {"sampler.candidate_multiple": "100000"})
    assert build("pded", None, {"sampler.candidate_multiple": 64}).sampler.candidate_multiple == 64
