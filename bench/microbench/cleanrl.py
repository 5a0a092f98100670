"""``perdpp microbench cleanrl``: training throughput on CartPole-v1 against CleanRL's ``dqn.py``, side by side.

Both sides train CleanRL's DQN with every hyperparameter of its ``dqn.py`` (the
``cleanrl-dqn`` preset's settings: 120-84 MLP, Adam lr 2.5e-4, MSE loss, batch 128,
replay 10000, learning from step 10000, one update every 10 steps, target copy every
500 steps, epsilon 1 to 0.05 over half the run), at a shorter budget: ``steps`` env
steps, epsilon over ``steps / 2`` on both sides (dqn.py's exploration fraction 0.5 of
its total). CleanRL's side is its own file, run unmodified from a CleanRL checkout in
the interpreter of its own environment (its pins: gymnasium 0.29, numpy 1): the
folder named by ``PERDPP_CLEANRL`` (holding ``cleanrl/dqn.py`` and ``cleanrl_utils/``)
and the Python named by ``PERDPP_CLEANRL_PYTHON`` (``make cleanrl-env`` builds one
in ``.venv-cleanrl``). Its throughput is the last ``SPS:`` it prints: its env steps
over the wall time of its training loop (its imports and set-up left out). Ours: the
whole ``agents.train`` (env, acting, replay, updates, metrics, the final greedy
episode) at S seeds in lockstep, env steps over wall time, set-up included. One torch
thread on both sides. Rows are interleaved and repeated; the page reports medians and
each row's ratio to dqn.py's median.
"""

from __future__ import annotations

import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

from perdpp import agents
from perdpp.bench.errors import UserError
from perdpp.bench.executors.provenance import version_of
from perdpp.bench.grid import load_preset
from perdpp.bench.microbench._page import median_run, medians, ratio_rows, when_and_where

PAGE = "microbench-cleanrl"
ENV_ID = "CartPole-v1"
PEER = "cleanrl dqn.py"
ROWS = ((PEER, 0), ("dqn S=1", 1), ("dqn S=10", 10))
#: Throughput target as a multiple of dqn.py's env steps per second.
TARGETS = {"dqn S=10": 10.0}
#: The preset whose settings copy dqn.py's Args (one source of truth for both this page and the reference page).
PRESET = "cleanrl-dqn"
EPOCH_STEPS = 5000
_SPS = re.compile(r"^SPS: (\d+)\s*$", re.MULTILINE)


def checkout() -> tuple[Path, str] | None:
    """The CleanRL checkout and its interpreter from the environment, or None when ``PERDPP_CLEANRL`` is unset.

    A checkout without ``cleanrl/dqn.py`` is a UserError naming what is missing.
    """
    root = os.environ.get("PERDPP_CLEANRL")
    if not root:
        return None
    path = Path(root).expanduser()
    if not (path / "cleanrl" / "dqn.py").is_file() or not (path / "cleanrl_utils").is_dir():
        raise UserError(
            f"PERDPP_CLEANRL={root!r} is not a CleanRL checkout: it needs cleanrl/dqn.py and cleanrl_utils/ "
            "(git clone https://github.com/vwxyzjn/cleanrl)"
        )
    python = os.environ.get("PERDPP_CLEANRL_PYTHON") or sys.executable
    if not Path(python).is_file():
        raise UserError(f"PERDPP_CLEANRL_PYTHON={python!r} is not a file (the Python of CleanRL's environment)")
    return path, python


def settings(steps: int) -> dict[str, Any]:
    """Our side's overrides: the ``cleanrl-dqn`` preset's on CartPole-v1 for ``steps`` env steps."""
    if steps % EPOCH_STEPS:
        raise ValueError(f"steps must be a multiple of {EPOCH_STEPS}, got {steps}")
    return {
        **load_preset(PRESET).set,
        "env.map": ENV_ID,
        "train.epochs": steps // EPOCH_STEPS,
        "agent.eps_decay_steps": steps // 2,
    }


def _ours(seeds: int, steps: int) -> dict[str, Any]:
    cfg = agents.build("dqn", "uniform", settings(steps))
    t0 = time.perf_counter()
    results = agents.train(cfg, list(range(seeds)), threads=1)
    wall = time.perf_counter() - t0
    total = sum(r.env_steps for r in results)
    return {"steps_per_s": total / wall, "wall_s": wall, "timing": results[0].timing, "env_steps": total}


def _theirs(peer: tuple[Path, str], steps: int) -> dict[str, Any]:
    root, python = peer
    env = {**os.environ, "PYTHONPATH": str(root), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    cmd = [python, str(root / "cleanrl" / "dqn.py"), "--env-id", ENV_ID, "--total-timesteps", str(steps)]
    cmd += ["--seed", "1", "--no-cuda"]
    with tempfile.TemporaryDirectory(prefix="perdpp-cleanrl-") as cwd:  # its runs/ folder of tensorboard logs
        t0 = time.perf_counter()
        done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
    sps = _SPS.findall(done.stdout)
    if done.returncode != 0 or not sps:
        last = (done.stderr.strip().splitlines() or done.stdout.strip().splitlines() or ["no output"])[-1]
        raise UserError(f"CleanRL's dqn.py failed (exit {done.returncode}): {last}")
    return {"steps_per_s": float(sps[-1]), "wall_s": wall}


def measure(quick: bool = False, repeats: int | None = None) -> dict[str, list[dict[str, Any]]]:
    """Interleaved repeats of every row; ``{row: [measurement, ...]}`` (no checkout -> no dqn.py row)."""
    steps = 15000 if quick else 50000
    repeats = repeats if repeats is not None else (1 if quick else 3)
    peer = checkout()
    t0 = time.perf_counter()
    _ours(2, EPOCH_STEPS)  # warm-up: numba kernels compiled or loaded from their cache, torch's first calls
    warm = time.perf_counter() - t0
    out: dict[str, list[dict[str, Any]]] = {name: [] for name, _ in ROWS}
    out["warm-up"] = [{"wall_s": warm}]
    for _ in range(repeats):
        for name, seeds in ROWS:
            if seeds:
                out[name].append(_ours(seeds, steps))
            elif peer is not None:
                out[name].append(_theirs(peer, steps))
    out["budget"] = [{"steps": steps}]
    return {k: v for k, v in out.items() if v}


def _env_bound(data: dict[str, list[dict[str, Any]]], row: str) -> float | None:
    """dqn.py's median time per env step over our ``row``'s env time per env step (median run): the ratio the row
    would reach if everything but the Gymnasium env's own steps cost nothing."""
    med = medians(data)
    if PEER not in med or row not in data:
        return None
    m = median_run(data[row])
    env_per_step = m["timing"]["env_s"] / m["env_steps"]  # the group's env time over all its seeds' steps
    return (1.0 / med[PEER]) / env_per_step if env_per_step > 0 else None


def page(data: dict[str, list[dict[str, Any]]], quick: bool) -> str:
    steps = data.get("budget", [{"steps": 0}])[0]["steps"]
    warm = data.get("warm-up", [{"wall_s": float("nan")}])[0]["wall_s"]
    lines = [
        "# Training throughput on CartPole-v1: our DQN against CleanRL's dqn.py",
        "",
        *when_and_where(),
        f"- versions: python {platform.python_version()}, torch {torch.__version__}, numba {version_of('numba')}, "
        f"gymnasium {version_of('gymnasium')} (dqn.py runs in its own environment, with its own versions)",
        f"- settings: dqn.py's hyperparameters (the `{PRESET}` preset's) on {ENV_ID}, {steps:,} env steps per seed, "
        f"epsilon 1 to 0.05 over {steps // 2:,} (dqn.py's exploration fraction 0.5), learning from step 10,000, "
        "one update every 10 steps, batch 128, one torch thread on both sides.",
        f"- {'QUICK run (smoke test, not for reporting)' if quick else 'full run'}: "
        f"{len(data.get('dqn S=1', []))} interleaved repeat(s) per row; medians. Warm-up (compile or cache load, "
        f"in no row): {warm:.1f} s.",
        "- command: `PERDPP_CLEANRL=PATH PERDPP_CLEANRL_PYTHON=.venv-cleanrl/bin/python "
        "perdpp microbench cleanrl --out leaderboards/`",
        "",
        f"`x {PEER}` is the median row over dqn.py's median; `per repeat` the range of row / dqn.py within each "
        "interleaved repeat. dqn.py's figure is the last `SPS:` it prints (its training loop only); ours include "
        "their set-up.",
        "",
        *ratio_rows(data, (name for name, _ in ROWS), PEER, TARGETS, "env steps/s"),
    ]
    if PEER not in medians(data):
        lines += [
            "",
            "No CleanRL checkout was given (`PERDPP_CLEANRL`, and `PERDPP_CLEANRL_PYTHON` for its environment; "
            "`make cleanrl-env CLEANRL=PATH`): no ratios.",
        ]
    lines += [
        "",
        "## Where our time goes (seconds, median run of each row)",
        "",
        "| row | wall | env | learner | sampler | other | bound if only the env cost time |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, seeds in ROWS:
        if not seeds or name not in data:
            continue
        m = median_run(data[name])
        t = m["timing"]
        bound = _env_bound(data, name)
        lines.append(
            f"| {name} | {m['wall_s']:.2f} | {t['env_s']:.2f} | {t['learner_s']:.2f} | {t['sampler_s']:.2f} "
            f"| {t['other_s'] + t['clustering_s']:.2f} | {'' if bound is None else f'{bound:.1f}x'} |"
        )
    lines += [
        "",
        "env = Gymnasium's own CartPole-v1 steps and resets (its Python code and wrappers); learner = acting forward "
        "passes and updates; sampler = add and sample. The last column is dqn.py's time per step over our env's "
        "time per step: the ratio the row would reach if acting, replay and learning cost nothing.",
        "",
    ]
    return "\n".join(lines)


def run(out: Path, quick: bool = False) -> str:
    """Measure, write the markdown page to ``out`` and return it."""
    text = page(measure(quick), quick)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(text)
    return text
