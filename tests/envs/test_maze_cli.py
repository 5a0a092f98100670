"""``perdpp maze``: outputs, and every user mistake as one line with exit code 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from perdpp import envs
from perdpp.bench.cli import main


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_solve_json(capsys) -> None:
    code, out, err = _run(capsys, "maze", "solve", "map1", "--json")
    assert code == 0 and err == ""
    data = json.loads(out)
    sol = envs.solve(envs.load_map("map1"))
    assert data == {
        "length": sol.length,
        "turns": sol.turns,
        "euclidean_length": sol.euclidean_length,
        "path": [list(p) for p in sol.path],
    }
    assert isinstance(data["length"], int) and isinstance(data["euclidean_length"], float)


def test_solve_summary(capsys) -> None:
    code, out, _ = _run(capsys, "maze", "solve", "sparse16@3")
    assert code == 0
    assert "moves" in out and "turns" in out and "sparse16@3" in out


def test_show_text_and_png(capsys, tmp_path) -> None:
    png = tmp_path / "m3.png"
    code, out, _ = _run(capsys, "maze", "show", "map3", "--png", str(png))
    assert code == 0
    grid = [line for line in out.splitlines() if not line.startswith(";")]
    assert len(grid) == 16
    assert sum(line.count("*") for line in grid) == envs.solve(envs.load_map("map3")).length - 1
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_generate_stdout_and_file(capsys, tmp_path) -> None:
    args = ["maze", "generate", "--height", "12", "--width", "20", "--density", "0.2", "--seed", "4"]
    code, out, _ = _run(capsys, *args)
    assert code == 0
    maze = envs.parse_map(out)
    assert maze == envs.MazeMap(maze.name, envs.generate(12, 20, 0.2, 4).grid, (0, 0), (11, 19))
    dest = tmp_path / "g.txt"
    code, _, _ = _run(capsys, *args, "--layout", "rooms", "--out", str(dest))
    assert code == 0
    assert envs.load_map(dest).digest() == envs.generate(12, 20, 0.2, 4, "rooms").digest()


def test_list(capsys) -> None:
    code, out, _ = _run(capsys, "maze", "list")
    assert code == 0
    for name in (*envs.paper_maps(), "map1-v0", "map2-v0", "map3-v0", *envs.FAMILIES, "paper1", "paper2", "paper3"):
        assert name in out


def test_describe_paper_maps_all_criteria_hold(capsys) -> None:
    code, out, err = _run(capsys, "maze", "describe", "map1", "map2", "map3")
    assert code == 0 and err == ""
    blocks = out.split("\n\n")
    assert len(blocks) == 3
    for role, block in enumerate(blocks, start=1):
        assert block.startswith(f"map{role}: 16x16")
        assert f"criteria as map{role} (all that apply hold)" in block
        assert "NO " not in block
        for g in ("0.80", "0.90", "0.95"):
            assert f"gamma {g}:" in block
    assert "C6 yes every route enters the lower left" in blocks[2]


def test_describe_json_matches_the_library(capsys) -> None:
    from perdpp.envs import criteria

    code, out, _ = _run(capsys, "maze", "describe", "map3", "paper1@2", "--json")
    assert code == 0
    first, second = json.loads(out)
    maze = envs.load_map("map3")
    m = criteria.measure(maze)
    assert first["measures"]["myopic_success"] == m.myopic_success
    assert first["measures"]["descent_end"] == list(m.descent_end)
    assert first["shortest_path"] == {"length": envs.solve(maze).length, "turns": envs.solve(maze).turns}
    assert [o["gamma"] for o in first["reward_optimal"]] == [0.8, 0.9, 0.95]
    assert first["reward_optimal"][1]["length"] == envs.reward_optimal(maze, 0.9).length
    assert list(first["criteria"]) == ["map3"] and first["criteria"]["map3"]["all_hold"] is True
    assert first["criteria"]["map3"]["C3"]["holds"] is None
    assert second["role"] == 1 and second["name"] == "paper1@2" and second["criteria"]["map1"]["all_hold"]


def test_describe_any_map_checks_every_role_or_the_one_asked(capsys, tmp_path) -> None:
    path = tmp_path / "mine.txt"
    path.write_text(envs.load_map("map1-v0").to_text())
    code, out, _ = _run(capsys, "maze", "describe", str(path), "--json")
    assert code == 0
    (d,) = json.loads(out)
    assert d["role"] is None and list(d["criteria"]) == ["map1", "map2", "map3"]
    assert d["criteria"]["map1"]["C4"]["holds"] is False  # the first reconstruction's Map 1: myopic success 0.02
    code, out, _ = _run(capsys, "maze", "describe", "map1-v0", "--as", "map2")
    assert code == 0 and "criteria as map2 (not all hold)" in out and "criteria as map1" not in out
    code, out, _ = _run(capsys, "maze", "describe", "sparse16@3")
    assert code == 0 and "criteria as map3" in out and "C0 NO " in out  # start (0, 0) is not Map 3's


@pytest.fixture()
def bad_map(tmp_path) -> Path:
    path = tmp_path / "bad.txt"
    path.write_text("S..#\n.x..\n....\n...G\n")
    return path


ERROR_CASES = {
    "missing-file": (["maze", "solve", "no/such/map.txt"], "unknown map"),
    "unknown-name": (["maze", "show", "map9"], "unknown map"),
    "unknown-family": (["maze", "solve", "huge99@1"], "unknown map family"),
    "bad-seed": (["maze", "solve", "sparse16@x"], "bad seed"),
    "bad-map": (["maze", "solve", "{bad}"], "bad.txt:2:2: unknown character"),
    "directory": (["maze", "show", "{tmp}"], "not a file"),
    "png-unwritable": (["maze", "show", "map1", "--png", "{tmp}/no/dir/x.png"], "cannot write"),
    "density-high": (["maze", "generate", "--height", "8", "--width", "8", "--density", "1", "--seed", "0"], "density"),
    "density-neg": (
        ["maze", "generate", "--height", "8", "--width", "8", "--density", "-0.1", "--seed", "0"],
        "density",
    ),
    "size-small": (["maze", "generate", "--height", "3", "--width", "8", "--density", "0.1", "--seed", "0"], "height"),
    "size-large": (["maze", "generate", "--height", "8", "--width", "300", "--density", "0.1", "--seed", "0"], "width"),
    "seed-neg": (["maze", "generate", "--height", "8", "--width", "8", "--density", "0.1", "--seed", "-2"], "seed"),
    "not-int": (
        ["maze", "generate", "--height", "x", "--width", "8", "--density", "0.1", "--seed", "0"],
        "invalid int",
    ),
    "bad-layout": (
        ["maze", "generate", "--height", "8", "--width", "8", "--density", "0.1", "--seed", "0", "--layout", "maze"],
        "invalid choice",
    ),
    "unsolvable": (
        ["maze", "generate", "--height", "4", "--width", "4", "--density", "0.85", "--seed", "0"],
        "no solvable",
    ),
    "out-unwritable": (
        [
            "maze",
            "generate",
            "--height",
            "8",
            "--width",
            "8",
            "--density",
            "0.1",
            "--seed",
            "0",
            "--out",
            "{tmp}/no/dir/m.txt",
        ],
        "cannot write",
    ),
    "missing-option": (["maze", "generate", "--height", "8"], "required"),
    "no-action": (["maze"], "required"),
    "bad-action": (["maze", "draw", "map1"], "invalid choice"),
    "no-map": (["maze", "solve"], "required"),
    "describe-unknown": (["maze", "describe", "map1", "map9"], "unknown map"),
    "describe-bad-file": (["maze", "describe", "{bad}"], "bad.txt:2:2: unknown character"),
    "describe-bad-member": (["maze", "describe", "paper3@x"], "bad member index"),
    "describe-far-member": (["maze", "describe", "paper3@5000"], "member index must be an integer in 0..999"),
    "describe-bad-role": (["maze", "describe", "map1", "--as", "map4"], "invalid choice"),
    "describe-bad-epsilon": (["maze", "describe", "map1", "--epsilon", "2"], "--epsilon"),
    "describe-no-map": (["maze", "describe"], "required"),
}


@pytest.mark.parametrize("case", list(ERROR_CASES))
def test_user_errors_exit_2_with_one_line(case: str, capsys, tmp_path, bad_map) -> None:
    argv, needle = ERROR_CASES[case]
    argv = [a.format(bad=bad_map, tmp=tmp_path) for a in argv]
    code, out, err = _run(capsys, *argv)
    assert code == 2
    assert err.startswith("perdpp") and err.count("\n") == 1, err
    assert needle in err
    assert "Traceback" not in err
    assert out == ""


def test_user_error_via_subprocess_has_no_traceback(tmp_path, bad_map) -> None:
    exe = Path(sys.executable).with_name("perdpp")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "perdpp.bench"]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    # One launch: the CLI imports every command (torch among them), which is slow.
    proc = subprocess.run(cmd + ["maze", "solve", str(bad_map)], capture_output=True, text=True, timeout=180, env=env)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"perdpp: {bad_map}:2:2: unknown character 'x' (valid: '#' '.' 'G' 'S')"
    ]
    assert proc.stdout == ""
