"""``perdpp microbench paper``: the paper preset's wall time against Stable-Baselines3 DQN on the same cores.

One process measures, in this order:

1. SB3 DQN (the ``perdpp microbench train`` settings) as ``workers`` processes at once, each
   ``learn(steps)`` from a fresh model: the aggregate env steps per second SB3 reaches on these cores;
2. the whole ``paper`` preset with ``perdpp bench --workers N`` into a fresh temporary store: its wall
   time and env steps;
3. SB3 again, as in 1.

The ratio is (grid env steps / grid wall) / (mean of the two SB3 aggregate rates): how many times
faster the grid trains than SB3 would train the same number of env steps on the same cores. The two
SB3 measurements bracket the grid, so a machine whose load changed shows it as a gap between them.

The fresh grid's per-run final success is also compared, cell by cell, with the committed per-run CSV
(``<out>/data/paper.csv``) where there is one: a reproducibility check of the page, since the grid is
rerun from nothing.

Writes ``<out>/microbench-paper.md`` and ``<out>/data/microbench-paper.json``; the paper page reads
the JSON and quotes the figures.
"""

from __future__ import annotations

import csv
import datetime as _dt
import json
import multiprocessing
import os
import platform
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

#: ``perdpp microbench paper`` writes ``<out>/microbench-paper.md``.
PAGE = "microbench-paper"
#: Where the measurement goes, relative to the pages' folder (the paper page reads it from there).
DATA = "data/microbench-paper.json"
#: The preset timed, and the one a ``--quick`` smoke run times instead.
PRESET, QUICK_PRESET = "paper", "quick"
WORKERS = 2
SB3_STEPS, QUICK_SB3_STEPS = 20_000, 1_000
#: The grid must train at least this many times faster than SB3 on the same cores.
TARGET = 8.0
COMMAND = "perdpp microbench paper --out leaderboards/"


def _sb3_worker(steps: int) -> dict[str, Any] | None:
    from perdpp.bench.microbench.train import _sb3

    return _sb3(steps)


def sb3_rate(workers: int, steps: int) -> dict[str, Any] | None:
    """SB3 DQN in ``workers`` processes at once: aggregate env steps/s (None if SB3 is not installed)."""
    ctx = multiprocessing.get_context("spawn")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        results = list(pool.map(_sb3_worker, [steps] * workers))
    wall = time.perf_counter() - t0
    if any(r is None for r in results):
        return None
    return {
        "processes": workers,
        "steps_each": steps,
        "wall_s": wall,
        "per_process_steps_per_s": [r["steps_per_s"] for r in results],
        # Each process's own learn() time: the aggregate is the sum of the processes' rates
        # (pool start-up and imports are not SB3's training time).
        "steps_per_s": sum(r["steps_per_s"] for r in results),
    }


def grid_run(preset: str, workers: int, store_path: Path) -> dict[str, Any]:
    """Run ``preset`` from nothing into ``store_path``; wall time, env steps, and each cell's final success."""
    from perdpp.bench.executors.experiment import run_experiment
    from perdpp.bench.grid import expand, load_preset
    from perdpp.bench.store import Store

    exp = expand(load_preset(preset))
    t0 = time.perf_counter()
    out = run_experiment(exp, str(store_path), workers=workers, progress=False)
    wall = time.perf_counter() - t0
    if not out.ok:
        raise RuntimeError(f"the {preset} grid failed: {out.failures[:1]}")
    store = Store(str(store_path))
    try:
        runs = store.runs(exp.name)
    finally:
        store.close()
    cells = {f"{r['config_hash']}:{r['seed']}": float(r["result"]["final_success"]) for r in runs}
    steps = sum(int(r["result"]["env_steps"]) for r in runs)
    return {
        "preset": preset,
        "workers": workers,
        "cells": len(runs),
        "env_steps": steps,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "final_success": cells,
    }


def compare_csv(cells: dict[str, float], csv_path: Path) -> dict[str, Any] | None:
    """Cells of the fresh grid against the committed per-run CSV: how many have the same final success."""
    if not csv_path.exists():
        return None
    with csv_path.open(newline="", encoding="utf-8") as fh:
        committed = {f"{r['config_hash']}:{r['seed']}": float(r["final_success"]) for r in csv.DictReader(fh)}
    shared = sorted(set(committed) & set(cells))
    same = [k for k in shared if committed[k] == cells[k]]
    return {
        "csv": str(csv_path),
        "shared": len(shared),
        "identical": len(same),
        "differ": [k for k in shared if committed[k] != cells[k]][:10],
    }


def measure(quick: bool, out_dir: Path) -> dict[str, Any]:
    from perdpp.bench.executors.provenance import git_info, machine_info, version_of

    preset = QUICK_PRESET if quick else PRESET
    steps = QUICK_SB3_STEPS if quick else SB3_STEPS
    before = sb3_rate(WORKERS, steps)
    with tempfile.TemporaryDirectory(prefix="perdpp-paper-speed-") as tmp:
        grid = grid_run(preset, WORKERS, Path(tmp) / "store.db")
    after = sb3_rate(WORKERS, steps)
    commit, dirty = git_info()
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    sb3 = None if before is None or after is None else (before["steps_per_s"] + after["steps_per_s"]) / 2
    check = compare_csv(grid.pop("final_success"), out_dir / "data" / f"{preset}.csv")
    return {
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": f"{commit[:10]}{' (dirty)' if dirty else ''}",
        "quick": quick,
        "machine": f"{machine_info()['cpu']}, {os.cpu_count()} cores, {platform.system()} {platform.release()}",
        "load_at_end": list(load),
        "versions": {k: version_of(k) for k in ("torch", "numpy", "numba", "scikit-learn", "stable-baselines3")},
        "sb3_before": before,
        "sb3_after": after,
        "sb3_steps_per_s": sb3,
        "grid": grid,
        "ratio": None if sb3 is None else grid["steps_per_s"] / sb3,
        "target": TARGET,
        "reproduced": check,
        "command": COMMAND,
    }


def speed_sentence(m: dict[str, Any]) -> str:
    """One line with the measurement's figures (the paper page quotes it)."""
    g = m["grid"]
    text = (
        f"the `{g['preset']}` preset from nothing with `--workers {g['workers']}`: {g['cells']} runs, "
        f"{g['env_steps']:,} env steps in {g['wall_s'] / 60:.1f} min of wall time ({g['steps_per_s']:,.0f} "
        "env steps/s)"
    )
    if m.get("sb3_steps_per_s"):
        text += (
            f"; Stable-Baselines3 DQN on the same {g['workers']} cores in the same run "
            f"{m['sb3_before']['steps_per_s']:,.0f} env steps/s before the grid and "
            f"{m['sb3_after']['steps_per_s']:,.0f} after: the grid trains {m['ratio']:.1f}x faster "
            f"(target >= {m['target']:g}x: {'met' if m['ratio'] >= m['target'] else 'not met'})"
        )
    return text + f" ({m['date']}, commit `{m['commit']}`, `{m['command']}`)."


def page(m: dict[str, Any]) -> str:
    g = m["grid"]
    lines = [
        "# The paper preset's wall time against Stable-Baselines3 DQN",
        "",
        f"- date: {m['date']}; commit {m['commit']}",
        f"- machine: {m['machine']}; load average at the end {m['load_at_end'][0]:.1f} / {m['load_at_end'][1]:.1f} / "
        f"{m['load_at_end'][2]:.1f}",
        "- versions: " + ", ".join(f"{k} {v}" for k, v in m["versions"].items()),
        f"- {'QUICK run (the quick preset; a smoke test, not for reporting)' if m['quick'] else 'full run'}",
        f"- command: `{m['command']}`",
        "- method: SB3 DQN (the `perdpp microbench train` settings) in one process per core, then the preset "
        "from nothing into a temporary store, then SB3 again; ratio = grid env steps/s over the mean SB3 "
        "aggregate rate.",
        "",
        "| measurement | env steps | wall s | env steps/s (aggregate) |",
        "|---|---|---|---|",
    ]
    for key, label in (("sb3_before", "SB3 DQN before"), ("sb3_after", "SB3 DQN after")):
        s = m.get(key)
        if s:
            lines.append(
                f"| {label} ({s['processes']} processes) | {s['processes'] * s['steps_each']:,} | "
                f"{s['wall_s']:.1f} | {s['steps_per_s']:,.0f} |"
            )
    lines.append(
        f"| `{g['preset']}` preset, {g['cells']} runs, --workers {g['workers']} | {g['env_steps']:,} | "
        f"{g['wall_s']:.1f} | {g['steps_per_s']:,.0f} |"
    )
    lines += ["", f"Result: {speed_sentence(m)}", ""]
    rep = m.get("reproduced")
    if rep is not None:
        lines += [
            f"Reproducibility: of the {rep['shared']} cells also in `{Path(rep['csv']).name}`, "
            f"{rep['identical']} have the same final success in this fresh run"
            + (
                f"; differing (first ten): {', '.join(rep['differ'])}. Runs reproduce bit for bit on the "
                "CPU model that made them, not across models: compare this page's machine with the "
                "paper page's"
                if rep["differ"]
                else ""
            )
            + ".",
            "",
        ]
    return "\n".join(lines)


def run(out: Path, quick: bool = False) -> str:
    """Measure, write the page to ``out`` and the JSON beside the other per-run data; return the page."""
    out = Path(out)
    m = measure(quick, out.parent)
    data = out.parent / DATA
    data.parent.mkdir(parents=True, exist_ok=True)
    data.write_text(json.dumps(m, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    text = page(m)
    out.write_text(text, encoding="utf-8")
    return text


def load(pages_dir: Path) -> dict[str, Any] | None:
    """The measurement committed beside the pages in ``pages_dir`` (None if there is none or it is a quick run)."""
    path = Path(pages_dir) / DATA
    if not path.exists():
        return None
    m = json.loads(path.read_text(encoding="utf-8"))
    return None if m.get("quick") else m
