"""``perdpp microbench train``: training throughput against Stable-Baselines3's DQN, side by side.

Settings shared by every row: Map 1, ``max_episode_steps`` 100, one torch
thread, one gradient update per env step, batch 32, the default MLP (64, 64), Adam
lr 1e-3, gamma 0.9, buffer 50k, target copy every 500 updates, Huber loss, gradient
clip 10, learning after 100 steps (so almost every step trains). Our rows run the
whole ``agents.train`` (env, acting, sampler, updates, per-epoch greedy rollouts,
metrics); SB3's row runs ``DQN.learn`` on ``envs.MazeEnv`` (its DummyVecEnv and Monitor
included). Throughput = env steps per wall second, aggregated over the seeds of a
lockstep group. Rows are measured in one process, interleaved, repeated; the page
reports medians and ratios to SB3's median.
"""

from __future__ import annotations

import platform
import time
from pathlib import Path
from typing import Any

import torch

from perdpp import agents
from perdpp.bench.executors.provenance import version_of
from perdpp.bench.microbench._page import median_run, medians, ratio_rows, when_and_where
from perdpp.bench.microbench._profiling import profile_table

COMMON = {
    "env.map": "map1",
    "env.max_episode_steps": 100,
    "agent.batch_size": 32,
    "agent.train_freq": 1,
    "agent.hidden": "64,64",
    "agent.learning_starts": 100,
    "agent.lr": 1e-3,
    "agent.gamma": 0.9,
    "agent.target_period": 500,
    "sampler.capacity": 50000,
    "train.epoch_steps": 500,
}


def _ours(agent: str, seeds: int, steps: int, **extra: object) -> dict[str, Any]:
    overrides = {**COMMON, "train.epochs": max(1, steps // 500), **extra}
    if agent != "dqn":
        overrides["agent.learning_starts"] = 200  # elastic buffers need batch_size segments first
    cfg = agents.build(agent, overrides=overrides)
    t0 = time.perf_counter()
    results = agents.train(cfg, list(range(seeds)), threads=1)
    wall = time.perf_counter() - t0
    total = sum(r.env_steps for r in results)
    return {"steps_per_s": total / wall, "wall_s": wall, "timing": results[0].timing, "updates": results[0].updates}


def _sb3(steps: int) -> dict[str, Any] | None:
    try:
        from stable_baselines3 import DQN
    except ImportError:
        return None
    from perdpp import envs

    torch.set_num_threads(1)
    env = envs.MazeEnv(map="map1", max_episode_steps=100)
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=50000,
        learning_starts=100,
        batch_size=32,
        gamma=0.9,
        train_freq=1,
        gradient_steps=1,
        target_update_interval=500,
        exploration_fraction=0.4,
        max_grad_norm=10,
        policy_kwargs={"net_arch": [64, 64]},
        device="cpu",
        verbose=0,
        seed=0,
    )
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0
    return {"steps_per_s": steps / wall, "wall_s": wall}


ROWS = (
    ("sb3 dqn", "sb3", 1),
    ("dqn S=1", "dqn", 1),
    ("dqn S=10", "dqn", 10),
    ("elastic S=1", "elastic", 1),
    ("elastic S=10", "elastic", 10),
    ("pded S=1", "pded", 1),
    ("pded S=10", "pded", 10),
    ("pded S=10, refit_every=20", "pded-k20", 10),
)

#: Throughput targets as multiples of SB3 DQN's env steps per second.
TARGETS = {"dqn S=1": 4.0, "dqn S=10": 15.0, "elastic S=10": 10.0, "pded S=10": 6.0}


def measure(quick: bool = False, repeats: int | None = None) -> dict[str, list[dict[str, Any]]]:
    """Interleaved repeats of every row; ``{row: [measurement, ...]}`` (SB3 absent -> no sb3 row)."""
    steps = 1000 if quick else 4000
    repeats = repeats if repeats is not None else (1 if quick else 5)
    # Warm-up: numba kernels (compiled, or loaded from their on-disk cache), torch first calls.
    # The same short runs twice: the difference is the one-off cost (compile or cache load).
    warm = []
    for _ in range(2):
        t0 = time.perf_counter()
        _ours("pded", 2, 500)
        _ours("dqn", 1, 500)
        warm.append(time.perf_counter() - t0)
    out: dict[str, list[dict[str, Any]]] = {name: [] for name, _, _ in ROWS}
    out["warm-up"] = [{"wall_s": warm[0], "again_s": warm[1]}]
    for _ in range(repeats):
        for name, agent, seeds in ROWS:
            if agent == "sb3":
                m = _sb3(steps)
            elif agent == "pded-k20":  # not the default: HDBSCAN refits half as often
                m = _ours("pded", seeds, steps, **{"elastic.refit_every": 20})
            else:
                m = _ours(agent, seeds, steps)
            if m is not None:
                out[name].append(m)
    return {k: v for k, v in out.items() if v}


def page(data: dict[str, list[dict[str, Any]]], quick: bool) -> str:
    sb3 = medians(data).get("sb3 dqn")
    warm = data.get("warm-up", [{}])[0]
    lines = [
        "# Training throughput: agents vs Stable-Baselines3 DQN",
        "",
        *when_and_where(),
        f"- versions: python {platform.python_version()}, torch {torch.__version__}, numpy {version_of('numpy')}, "
        f"numba {version_of('numba')}, scikit-learn {version_of('scikit-learn')}, gymnasium {version_of('gymnasium')}, "
        f"stable-baselines3 {version_of('stable-baselines3')}",
        "- settings: Map 1, episodes of <= 100 steps, one torch thread, one update per env step, batch 32, MLP 64-64, "
        "Adam lr 1e-3, gamma 0.9, target copy every 500 updates, Huber loss, grad clip 10, learning from step 100 "
        "(200 for elastic and pded); elastic = Elastic DQN (HDBSCAN on a bank of 256 Q-vectors, refit every 10 "
        "steps, uniform replay); pded = elastic + per_dpp (K = 4 x 32 candidates, fresh TD errors for all K); "
        "per-epoch diagnostics on (the defaults).",
        f"- {'QUICK run (smoke test, not for reporting)' if quick else 'full run'}: "
        f"{len(data.get('sb3 dqn', data.get('dqn S=1', [0])))} interleaved repeat(s) per row; medians.",
        "- compile time apart: numba kernels are cached on disk (cache=True) and warmed once before the rows; "
        + (
            f"two short runs (pded S=2 and dqn S=1, 500 steps) took {warm['wall_s']:.1f} s the first time and "
            f"{warm['again_s']:.1f} s again: {warm['wall_s'] - warm['again_s']:.1f} s of one-off compile/cache load "
            "and first calls, in no row."
            if warm
            else "no warm-up recorded."
        ),
        "- command: `perdpp microbench train --out leaderboards/`",
        "",
        "`x SB3` is the median row over the median SB3 run; `per repeat` the range of row / SB3 within each "
        "interleaved repeat (how much the ratio moves with the machine's load).",
        "",
        *ratio_rows(data, (name for name, _, _ in ROWS), "sb3 dqn", TARGETS, "env steps/s"),
    ]
    if sb3 is None:
        lines += [
            "",
            "stable-baselines3 is not installed (`pip install stable-baselines3`, the `peers` extra): no ratios.",
        ]
    lines += [
        "",
        "## Where the time goes (seconds, median run of each row)",
        "",
        "| row | wall | env | learner | sampler | clustering | other |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, v in data.items():
        if "timing" not in v[0] or "steps_per_s" not in v[0]:
            continue
        m = median_run(v)
        t = m["timing"]
        lines.append(
            f"| {name} | {m['wall_s']:.2f} | {t['env_s']:.2f} | {t['learner_s']:.2f} | {t['sampler_s']:.2f} "
            f"| {t['clustering_s']:.2f} | {t['other_s']:.2f} |"
        )
    lines += [
        "",
        "learner = acting forward passes + updates (+ the TD errors per_dpp asks for); sampler = add, "
        "sample, priority updates; clustering = memory bank, HDBSCAN refits, nearest-neighbour labels; other = "
        "segmenter, episode records, end-of-epoch greedy rollouts.",
        "",
    ]
    return "\n".join(lines)


def profile_rows(agent: str = "pded", seeds: int = 10, steps: int = 1000, top: int = 15) -> list[str]:
    """Markdown rows: the ``top`` functions by own time (cProfile) of one short training run."""
    return profile_table(f"{agent} S={seeds}, {steps} steps", lambda: _ours(agent, seeds, steps), top)


def run(out: Path, quick: bool = False) -> str:
    """Measure, write the markdown page to ``out`` and return it.

    When a target is missed, the page adds a cProfile of that row (where the time goes).
    """
    data = measure(quick)
    text = page(data, quick)
    med = medians(data)
    sb3 = med.get("sb3 dqn")
    missed = [name for name, tgt in TARGETS.items() if sb3 and name in med and med[name] / sb3 < tgt]
    for name in missed:
        agent, seeds = name.split(" S=")
        text += "\n".join(profile_rows(agent, int(seeds), 500 if quick else 1000))
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(text)
    return text
