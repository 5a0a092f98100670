"""A cProfile table of one call, as markdown rows for a microbenchmark page."""

from __future__ import annotations

import cProfile
import pstats
from collections.abc import Callable
from pathlib import Path


def profile_table(title: str, fn: Callable[[], object], top: int = 15) -> list[str]:
    """Markdown rows: a ``## Profile: title`` heading, then the ``top`` functions of ``fn()`` by own time."""
    prof = cProfile.Profile()
    prof.enable()
    fn()
    prof.disable()
    stats = pstats.Stats(prof)
    total = sum(v[2] for v in stats.stats.values()) or 1.0  # type: ignore[attr-defined]
    rows = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:top]  # type: ignore[attr-defined]
    out = [f"## Profile: {title} (cProfile, own time)", "", "| function | calls | own s | share |", "|---|---|---|---|"]
    for (file, line, name), (_, ncalls, tottime, _, _) in rows:
        where = f"{Path(file).name}:{line}({name})" if line else name
        out.append(f"| `{where}` | {ncalls} | {tottime:.2f} | {tottime / total:.0%} |")
    return out + [""]
