"""Command-line lists of a grid: an empty entry is a mistake said in one line, and two names of one map are
refused rather than run twice as two maps."""

from __future__ import annotations

import pytest

from perdpp.bench.cli import main
from perdpp.bench.grid import GridError, split_list


@pytest.mark.parametrize("text", ["map1,,map2", "map1,", ",map1", "map1, ,map2"])
def test_an_empty_entry_is_one_line(text: str) -> None:
    with pytest.raises(GridError, match=r"--maps '.*': an empty entry \(give names separated by single commas\)"):
        split_list(text, "--maps")


def test_names_are_stripped_and_a_blank_list_is_empty() -> None:
    assert split_list(" map1 , map2 ", "--maps") == ["map1", "map2"]
    assert split_list("   ", "--maps") == []


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--maps", "map1,,map2"], "--maps 'map1,,map2': an empty entry"),
        (["--runs", "dqn,,nstep", "--maps", "map1"], "--runs 'dqn,,nstep': an empty entry"),
        (["--maps", "map1,map1-v1"], "maps 'map1' and 'map1-v1' are the same map"),
    ],
)
def test_the_cli_refuses_in_one_line(tmp_path, capsys, args: list[str], needle: str) -> None:  # noqa: ANN001
    base = ["bench", "--dry-run", "--store", str(tmp_path / "s.db")]
    code = main([*base, *(["--runs", "dqn"] if "--runs" not in args else []), *args])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "s.db").exists()


def test_distinct_maps_and_family_members_still_run(tmp_path, capsys) -> None:  # noqa: ANN001
    args = ["bench", "--dry-run", "--runs", "dqn", "--maps", "map1,map1-v0,map2,sparse16@0-1"]
    assert main([*args, "--store", str(tmp_path / "s")]) == 0
    assert "5 cells" in capsys.readouterr().err


def test_a_narrower_grid_under_an_experiments_name_says_what_it_leaves_out(tmp_path, capsys) -> None:  # noqa: ANN001
    from perdpp.bench.executors.experiment import run_experiment
    from perdpp.bench.grid import GridSpec, expand, merge_flags

    def runner(task, progress) -> list[dict]:  # noqa: ANN001
        return [{"seed": s, "map_digest": "x", "final_success": 0.5, "curve": []} for s in task.seeds]

    store = str(tmp_path / "s.db")
    wide = expand(merge_flags(GridSpec(name="e"), runs="dqn", maps="map1,map2", seeds="0-1"))
    assert run_experiment(wide, store, runner=runner).ok
    capsys.readouterr()
    narrow = expand(merge_flags(GridSpec(name="e"), runs="dqn", maps="map1", seeds="0-1"))
    assert run_experiment(narrow, store, runner=runner).ok
    err = capsys.readouterr().err
    assert "experiment e now holds this grid's 2 cells; 2 done cell(s) it held before are left out of it" in err
    assert run_experiment(wide, store, runner=runner).ok  # the whole grid again: nothing left out, nothing rerun
    assert "left out" not in capsys.readouterr().err
