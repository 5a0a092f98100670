"""The lines every training-throughput page shares: when and where it ran, and each row's ratio to a peer.

Ratios come from one run, so they hold under a machine's load; absolute figures do not.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import statistics
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from perdpp.bench.executors.provenance import git_info, machine_info


def medians(data: Mapping[str, Sequence[Mapping[str, Any]]]) -> dict[str, float]:
    """Each row's median ``steps_per_s`` over its repeats (rows without one, such as the warm-up, left out)."""
    return {k: statistics.median(m["steps_per_s"] for m in v) for k, v in data.items() if "steps_per_s" in v[0]}


def median_run(runs: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
    """The run of median ``steps_per_s`` among a row's repeats (the upper middle one of an even count)."""
    return sorted(runs, key=lambda m: m["steps_per_s"])[len(runs) // 2]


def when_and_where() -> list[str]:
    """The page's date and commit line, and its machine line with the load average at the end."""
    commit, dirty = git_info()
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return [
        f"- date: {_dt.datetime.now(_dt.UTC).strftime('%Y-%m-%d %H:%M UTC')}; commit {commit[:7]}"
        f"{' (dirty)' if dirty else ''}",
        f"- machine: {machine_info()['cpu']}, {os.cpu_count()} cores, {platform.system()} {platform.release()}; "
        f"load average at the end {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (other jobs share the cores: "
        "compare ratios, not absolute figures)",
    ]


def ratio_rows(
    data: Mapping[str, Sequence[Mapping[str, Any]]],
    rows: Iterable[str],
    peer: str,
    targets: Mapping[str, float],
    unit: str,
) -> list[str]:
    """The ratio table: per row its median throughput, its median over the ``peer`` row's median, that ratio's
    range within each interleaved repeat, and its target (rows with no measurement left out)."""
    med = medians(data)
    base = med.get(peer)
    peer_runs = [m["steps_per_s"] for m in data.get(peer, []) if "steps_per_s" in m]
    lines = [
        f"| row | {unit} (aggregate) | x {peer} | per repeat | target | met |",
        "|---|---|---|---|---|---|",
    ]
    for name in rows:
        if name not in med:
            continue
        ratio = med[name] / base if base else None
        per = [m["steps_per_s"] / b for m, b in zip(data[name], peer_runs)] if name != peer else []
        spread = f"{min(per):.2f}-{max(per):.2f}" if per else ""
        tgt = targets.get(name)
        met = "" if tgt is None or ratio is None else ("yes" if ratio >= tgt else "no")
        lines.append(
            f"| {name} | {med[name]:,.0f} | {'' if ratio is None else f'{ratio:.2f}'} | {spread} | "
            f"{'' if tgt is None else f'>= {tgt:g}x'} | {met} |"
        )
    return lines
