"""How the pages spell numbers, intervals and tables (every section uses these).

Rates are stored in [0, 1] and shown in % with one decimal. A value a run does
not have (None in the store, NaN here) is left out of means; a cell with no
value at all reads ``n/a``.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from perdpp.bench import stats


def pct(x: float) -> str:
    """A rate in [0, 1] as a percentage with one decimal (``n/a`` for NaN)."""
    return "n/a" if x != x else f"{100 * x:.1f}"


def ci_pct(ci: stats.Interval) -> str:
    """A rate's interval in %: ``point [low, high]``."""
    return f"{pct(ci.point)} [{pct(ci.low)}, {pct(ci.high)}]"


def ci_num(ci: stats.Interval, digits: int = 1) -> str:
    """An interval as it is: ``point [low, high]`` with ``digits`` decimals."""
    return f"{ci.point:.{digits}f} [{ci.low:.{digits}f}, {ci.high:.{digits}f}]"


def ci_prob(ci: stats.Interval) -> str:
    """A probability's interval with two decimals."""
    return f"{ci.point:.2f} [{ci.low:.2f}, {ci.high:.2f}]"


def mean_std(x: np.ndarray | Sequence[float], scale: float = 1.0, digits: int = 1) -> str:
    """``mean +- sample std`` of the values present (NaN left out), times ``scale``; ``n/a`` when none is."""
    arr = np.asarray(x, dtype=float)
    arr = arr[~np.isnan(arr)] * scale
    if arr.size == 0:
        return "n/a"
    sd = float(np.std(arr, ddof=1)) if arr.size > 1 else 0.0
    return f"{float(np.mean(arr)):.{digits}f} +- {sd:.{digits}f}"


def mean_present(x: np.ndarray | Sequence[float | None]) -> float:
    """The mean of the values present (None and NaN left out); NaN when none is."""
    arr = np.asarray(x, dtype=float)
    arr = arr[~np.isnan(arr)]
    return float(np.mean(arr)) if arr.size else float("nan")


def nanmean(x: np.ndarray | Sequence[float | None], digits: int) -> str:
    """The mean of the values present with ``digits`` decimals; ``n/a`` when none is."""
    m = mean_present(x)
    return "n/a" if m != m else f"{m:.{digits}f}"


def dash(v: object) -> str:
    """A value that may be missing: ``-`` for None."""
    return "-" if v is None else str(v)


def table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    """A markdown table's lines."""
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return out


#: The longest file-name stem a page takes from its experiment's name (file systems allow 255 bytes).
SLUG_MAX = 100


def slug(text: str) -> str:
    """``text`` as a file-name stem: runs of characters other than letters, digits, ``.``, ``-`` and ``_``
    become ``_``; a result longer than :data:`SLUG_MAX` keeps its first 80 characters and ends with 16 hex
    digits of the name's sha256, so distinct names keep distinct files."""
    out = re.sub(r"[^\w.-]+", "_", text, flags=re.ASCII)
    if len(out) <= SLUG_MAX:
        return out
    return f"{out[:80]}-{hashlib.sha256(text.encode('utf-8')).hexdigest()[:16]}"


def map_title(m: str) -> str:
    """A heading for a map: ``Map 1 (map1)``, ``Map 1 (map1-v0)`` for the paper's maps, else the name."""
    hit = re.fullmatch(r"map(\d)(-v\d+)?", m)
    return f"Map {hit.group(1)} ({m})" if hit else m


def seed_text(seeds: list[int]) -> str:
    """Sorted seeds as ``a-b`` when they are a run of three or more, else a comma list."""
    if seeds and seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(str(s) for s in seeds)
