"""The command line in scripts: pipes, usage, version, plain help, JSON outputs."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from perdpp import __version__
from perdpp.bench.cli import COMMANDS, main, plain

REPO = Path(__file__).resolve().parents[2]


def _cli() -> list[str]:
    exe = Path(sys.executable).with_name("perdpp")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "perdpp.bench"]


@pytest.mark.parametrize(
    "command",
    [
        "config --list",
        "bench --preset paper --dry-run",
        "maze list",
        "maze show map1",
    ],
)
def test_closed_pipe_ends_quietly(command: str) -> None:
    if shutil.which("head") is None:
        pytest.skip("no head")
    cli = " ".join(_cli())
    proc = subprocess.run(
        ["bash", "-o", "pipefail", "-c", f"{cli} {command} | head -n 1"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd="/",
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr
    assert proc.stdout.count("\n") == 1


def test_bare_command_prints_usage(capsys) -> None:
    assert main([]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: perdpp")
    for c in COMMANDS:
        assert c.replace("_", "-") in out


def test_version(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"perdpp {__version__}"


@pytest.mark.parametrize("command", [None, *COMMANDS])
def test_help_is_plain_words(command: str | None, capsys) -> None:
    argv = ["--help"] if command is None else [command.replace("_", "-"), "--help"]
    with pytest.raises(SystemExit):
        main(argv)
    out = capsys.readouterr().out
    assert "``" not in out and not re.search(r":[a-z]+:`", out), out


def test_plain_strips_markup() -> None:
    assert (
        plain("``perdpp train`` and :func:`envs.load_map` and :class:`~agents.Learner`")
        == "perdpp train and envs.load_map and agents.Learner"
    )


def test_static_help_lists_match_their_sources() -> None:
    from perdpp import agents, envs
    from perdpp.bench.commands import maze, train
    from perdpp.bench.tune import defaults, spec, storage, trainer

    builtins = [n.strip() for n in train.AGENT_HELP.split(" or ")[0].split(",")]
    assert set(builtins) <= set(agents.available())
    assert tuple(maze.LAYOUTS) == tuple(envs.LAYOUTS)
    assert storage.DEFAULT_STORAGE == defaults.DEFAULT_STORAGE and spec.PRUNERS == defaults.PRUNERS
    assert trainer.DEFAULT_TRAINER == defaults.DEFAULT_TRAINER


def test_json_outputs(capsys, tmp_path) -> None:
    assert main(["maze", "list", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert {m["name"] for m in listed["multi"]} >= {"multi_cross", "multi_pair"}
    assert {m["name"] for m in listed["paper"]} >= {"map1", "map2", "map3"}
    assert main(["bench", "--preset", "quick", "--dry-run", "--json"]) == 0
    dry = json.loads(capsys.readouterr().out)
    assert dry["experiment"] == "quick" and len(dry["cells"]) == 18 and dry["groups"] == 6
    assert {"label", "map", "seed", "config_hash", "variant"} <= set(dry["cells"][0])


def test_maze_solve_and_show_handle_multi_agent_maps(capsys) -> None:
    assert main(["maze", "solve", "multi_cross", "--json"]) == 0
    solved = json.loads(capsys.readouterr().out)
    assert set(solved["agents"]) == {"A", "B", "C"}
    assert solved["sum_length"] == sum(a["length"] for a in solved["agents"].values())
    assert main(["maze", "show", "multi_pair"]) == 0
    assert "2 agents" in capsys.readouterr().out
    assert main(["maze", "show", "multi_pair", "--png", "x.png"]) == 2
    assert "single-agent" in capsys.readouterr().err


def test_help_is_fast_enough_to_not_load_torch() -> None:
    # Speed itself is measured in tests/benchmarks; here only that --help stays light.
    env = dict(os.environ)
    code = (
        "import sys; from perdpp.bench.cli import main\ntry: main(['train', '--help'])\nexcept SystemExit: pass\n"
        "assert 'torch' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, env=env, timeout=60, cwd="/")
