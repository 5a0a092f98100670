"""The install: one top-level package ``perdpp``, every subpackage in the wheel, no bare names."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FOLDERS = {
    "envs": "perdpp.envs",
    "samplers": "perdpp.samplers",
    "agents": "perdpp.agents",
    "bench": "perdpp.bench",
    "integrations": "perdpp.integrations",
}


def _packages_on_disk() -> set[str]:
    found = {"perdpp"}
    for folder, name in FOLDERS.items():
        for init in (REPO / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(REPO / folder)
            found.add(".".join([name, *rel.parts]))
    return found


def test_pyproject_lists_every_subpackage() -> None:
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert set(cfg["packages"]) == _packages_on_disk()
    assert {k: v for k, v in cfg["package-dir"].items() if k != "perdpp"} == {v: k for k, v in FOLDERS.items()}


def test_no_module_of_the_suite_loads_under_a_bare_name() -> None:
    # A child started in the repository root (where the bare names are importable)
    # imports every module of the suite and runs a CLI path.
    code = (
        "import importlib, pkgutil, sys, perdpp\n"
        "for pkg in ('envs', 'samplers', 'agents', 'bench', 'integrations'):\n"
        "    mod = importlib.import_module('perdpp.' + pkg)\n"
        "    for info in pkgutil.walk_packages(mod.__path__, 'perdpp.' + pkg + '.'):\n"
        "        if info.name.startswith('perdpp.integrations.'):\n"
        "            continue  # optional extras\n"
        "        if info.name.endswith('__main__') or info.name.endswith('.child'):\n"
        "            continue  # entry points: run, not imported\n"
        "        importlib.import_module(info.name)\n"
        "from perdpp.bench.cli import main\n"
        "assert main(['maze', 'list', '--json']) == 0\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('envs', 'samplers', 'agents', 'bench', "
        "'integrations'))\n"
        "print('BARE', bad)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "BARE []" in out.stdout


HEAVY = ("torch", "optuna", "numba", "sklearn")


def test_help_imports_no_heavy_module() -> None:
    from perdpp.bench.cli import COMMANDS

    code = (
        "import sys, contextlib, io\n"
        "from perdpp.bench.cli import main\n"
        "for argv in [['--help']] + [[c.replace('_', '-'), '--help'] for c in sys.argv[1:]]:\n"
        "    with contextlib.redirect_stdout(io.StringIO()):\n"
        "        try:\n"
        "            main(argv)\n"
        "        except SystemExit:\n"
        "            pass\n"
        f"print('HEAVY', sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code, *COMMANDS], cwd="/", capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "HEAVY []" in out.stdout


def test_wheel_installs_only_perdpp_and_runs(tmp_path: Path) -> None:
    """Build the wheel offline, install it into a fresh venv, use it from outside the repository."""
    dist = tmp_path / "dist"
    src = tmp_path / "src"  # setuptools writes build/ beside the sources: build a copy, not the checkout
    shutil.copytree(
        REPO,
        src,
        ignore=shutil.ignore_patterns(
            ".venv", ".git", "build", "results", "leaderboards", "__pycache__", "*.egg-info", ".hypothesis"
        ),
    )
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist), str(src)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    (wheel,) = dist.glob("perdpp_bench-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
    top = {n.split("/", 1)[0] for n in names if not n.split("/", 1)[0].endswith((".dist-info", ".data"))}
    assert top == {"perdpp"}
    for needed in (
        "perdpp/envs/multi/__init__.py",
        "perdpp/bench/commands/bench.py",
        "perdpp/bench/tune/child.py",
        "perdpp/envs/maps/map1-v1.txt",
        "perdpp/envs/maps/map1-v0.txt",
        "perdpp/bench/presets/quick.toml",
        "perdpp/agents/multi/__init__.py",
    ):
        assert needed in names, needed
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    site = next((venv / "lib").glob("python*/site-packages"))
    # The dependencies come from this interpreter's site-packages (no network); the suite only from the wheel.
    deps = [p for p in sys.path if p.endswith("site-packages")]
    (site / "zz_deps.pth").write_text("\n".join(deps) + "\n")
    py = venv / "bin" / "python"
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(wheel)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    code = (
        "import sys, gymnasium as gym\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "import perdpp, perdpp.envs\n"
        "assert 'site-packages' in perdpp.envs.__file__ and 'editable' not in perdpp.envs.__file__, "
        "perdpp.envs.__file__\n"
        "check_env(gym.make('perdpp.envs:perdpp/Maze-Map1-v0').unwrapped)\n"
        "from perdpp.bench.cli import main\n"
        "assert main(['bench', '--preset', 'quick', '--dry-run']) == 0\n"
        "print('OK', perdpp.__version__)\n"
    )
    out = subprocess.run([str(py), "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "OK" in out.stdout
    # The console script works from the installed wheel, outside the repository.
    out = subprocess.run(
        [str(venv / "bin" / "perdpp"), "maze", "list"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0 and "map1" in out.stdout, out.stderr[-2000:]
