"""``perdpp microbench sb3``: Stable-Baselines3 DQN with the suite's PER and PER-DPP buffers vs SB3's own.

Rows, each at ``train_freq`` 4 (SB3's default) and 1: SB3's ``DQN`` with its
uniform ``ReplayBuffer``; :class:`~perdpp.integrations.sb3.PERDQN` with
``PERReplayBuffer``; ``PERDQN`` with ``PERDPPReplayBuffer`` (K = 4 x 32
candidates, fresh |TD| for all K before the DPP stage, the paper's order).
Same env (Map 1, episodes of <= 100 steps), one torch thread, batch 32, MLP
64-64, Adam lr 1e-3, gamma 0.9, buffer 50k, target copy every 500 steps,
learning from step 100, seed 0. Each measurement is one ``learn(steps)`` from
a fresh model (DummyVecEnv and Monitor included); rows are interleaved (in a
rotated order) and repeated in one process, and the page reports medians of
the time per env step and its ratio to the uniform row at the same
``train_freq`` (target for PER: at most 1.3x). Two clocks: wall time, and the
process's CPU time, which other jobs on a shared machine do not inflate (the
run is single-threaded: one torch thread, numba kernels serial); the target
is judged on CPU time, and both are shown.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import statistics
import time
from pathlib import Path
from typing import Any

import torch

from perdpp.bench.executors.provenance import git_info, machine_info, version_of
from perdpp.bench.microbench._profiling import profile_table

#: ``perdpp microbench sb3`` writes ``<out>/microbench-sb3.md`` (a companion of ``train.md``).
PAGE = "microbench-sb3"
TRAIN_FREQS = (4, 1)
BUFFERS = ("uniform", "per", "per_dpp")
TARGET = 1.3  # PER time per env step / uniform time per env step, at most
SETTINGS = dict(
    learning_rate=1e-3,
    buffer_size=50_000,
    learning_starts=100,
    batch_size=32,
    gamma=0.9,
    target_update_interval=500,
    exploration_fraction=0.4,
    max_grad_norm=10,
    policy_kwargs={"net_arch": [64, 64]},
    device="cpu",
    verbose=0,
    seed=0,
)


def _model(buffer: str, train_freq: int) -> Any:
    from stable_baselines3 import DQN

    from perdpp import envs
    from perdpp.integrations.sb3 import PERDQN, PERDPPReplayBuffer, PERReplayBuffer

    env = envs.MazeEnv(map="map1", max_episode_steps=100)
    if buffer == "uniform":
        return DQN("MlpPolicy", env, train_freq=train_freq, **SETTINGS)
    cls = PERReplayBuffer if buffer == "per" else PERDPPReplayBuffer
    return PERDQN("MlpPolicy", env, train_freq=train_freq, replay_buffer_class=cls, **SETTINGS)


def run_one(buffer: str, train_freq: int, steps: int) -> dict[str, Any]:
    """One fresh ``learn(steps)``: ``{"steps", "steps_per_s", "us_per_step", "cpu_us_per_step", "wall_s",
    "updates"}``."""
    torch.set_num_threads(1)
    model = _model(buffer, train_freq)
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "steps": steps,
        "steps_per_s": steps / wall,
        "us_per_step": 1e6 * wall / steps,
        "cpu_us_per_step": 1e6 * cpu / steps,
        "wall_s": wall,
        "updates": int(model._n_updates),
    }


def measure(
    quick: bool = False, steps: int | None = None, repeats: int | None = None
) -> dict[tuple[int, str], list[dict[str, Any]]]:
    """Interleaved repeats of every row: ``{(train_freq, buffer): [measurement, ...]}``."""
    steps = steps if steps is not None else (1000 if quick else 3000)
    repeats = repeats if repeats is not None else (1 if quick else 5)
    for buffer in BUFFERS:  # warm-up: numba kernels (JIT or cache), torch first calls
        run_one(buffer, 1, 300)
    out: dict[tuple[int, str], list[dict[str, Any]]] = {(f, b): [] for f in TRAIN_FREQS for b in BUFFERS}
    keys = list(out)
    for r in range(repeats):
        for key in keys[r % len(keys) :] + keys[: r % len(keys)]:  # rotated: no row always runs first
            out[key].append(run_one(key[1], key[0], steps))
    return out


def medians(
    data: dict[tuple[int, str], list[dict[str, Any]]], field: str = "cpu_us_per_step"
) -> dict[tuple[int, str], float]:
    """Median microseconds per env step of each row (``field``: ``cpu_us_per_step`` or ``us_per_step``, wall)."""
    return {k: statistics.median(m[field] for m in v) for k, v in data.items()}


def ratios(
    data: dict[tuple[int, str], list[dict[str, Any]]], field: str = "cpu_us_per_step"
) -> dict[tuple[int, str], float]:
    """Median time per env step of each row over the uniform row's at the same ``train_freq``."""
    med = medians(data, field)
    return {k: v / med[(k[0], "uniform")] for k, v in med.items()}


def page(data: dict[tuple[int, str], list[dict[str, Any]]], quick: bool) -> str:
    wall, wall_rat = medians(data, "us_per_step"), ratios(data, "us_per_step")
    cpu, rat = medians(data), ratios(data)
    commit, dirty = git_info()
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    first = next(iter(data.values()))
    lines = [
        "# Stable-Baselines3 DQN with the suite's PER and PER-DPP buffers",
        "",
        f"- date: {_dt.datetime.now(_dt.UTC).strftime('%Y-%m-%d %H:%M UTC')}; "
        f"commit {commit[:7]}{' (dirty)' if dirty else ''}",
        f"- machine: {machine_info()['cpu']}, {os.cpu_count()} cores, {platform.system()} {platform.release()}; "
        f"load average at the end {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (other jobs share the cores: "
        "compare ratios, not absolute figures)",
        f"- versions: python {platform.python_version()}, torch {torch.__version__}, numpy {version_of('numpy')}, "
        f"numba {version_of('numba')}, gymnasium {version_of('gymnasium')}, "
        f"stable-baselines3 {version_of('stable-baselines3')}",
        "- settings: Map 1, episodes of <= 100 steps, one torch thread, batch 32, MLP 64-64, Adam lr 1e-3, "
        "gamma 0.9, buffer 50k, target copy every 500 steps, Huber loss, grad clip 10, learning from step 100, "
        f"{first[0]['steps']} env steps per run; uniform = SB3's `DQN` + its "
        "`ReplayBuffer`; per = `PERDQN` + `PERReplayBuffer` (alpha 0.6, beta 0.4 -> 1); per_dpp = `PERDQN` + "
        "`PERDPPReplayBuffer` (K = 4 x 32 candidates, fresh |TD| for all K, greedy DPP MAP).",
        f"- {'QUICK run (smoke test, not for reporting)' if quick else 'full run'}: "
        f"{len(first)} interleaved repeat(s) per row, each a fresh model; medians. CPU = this process's CPU "
        "time (single-threaded run; not inflated by other jobs), the clock the target is judged on.",
        "- command: `perdpp microbench sb3 --out leaderboards/`",
        "",
        "| train_freq | buffer | env steps/s (wall) | us per env step, wall | x uniform, wall "
        "| us per env step, CPU | x uniform, CPU | target | met |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, us in cpu.items():
        freq, buffer = key
        is_per = buffer == "per"
        lines.append(
            f"| {freq} | {buffer} | {1e6 / wall[key]:,.0f} | {wall[key]:,.0f} | {wall_rat[key]:.2f} "
            f"| {us:,.0f} | {rat[key]:.2f} | {f'<= {TARGET:g}x' if is_per else ''} | "
            f"{('yes' if rat[key] <= TARGET else 'no') if is_per else ''} |"
        )
    lines += [
        "",
        "Gradient updates per run (identical across buffers at one train_freq): "
        + ", ".join(f"train_freq {f}: {data[(f, 'uniform')][0]['updates']}" for f in TRAIN_FREQS),
        "",
    ]
    return "\n".join(lines)


def profile_rows(buffer: str, train_freq: int, steps: int, top: int = 15) -> list[str]:
    """Markdown rows: the ``top`` functions by own time (cProfile) of one run."""
    return profile_table(
        f"{buffer}, train_freq {train_freq}, {steps} steps", lambda: run_one(buffer, train_freq, steps), top
    )


def run(out: Path, quick: bool = False) -> str:
    """Measure, write the markdown page to ``out`` and return it (a missed target adds a profile of that row)."""
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        from perdpp.bench.errors import UserError

        raise UserError("microbench sb3 needs Stable-Baselines3: pip install 'perdpp-bench[sb3]'") from None
    data = measure(quick)
    text = page(data, quick)
    rat = ratios(data)
    for freq in TRAIN_FREQS:
        if rat[(freq, "per")] > TARGET:
            text += "\n".join(profile_rows("per", freq, 500 if quick else 2000))
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(text)
    return text
