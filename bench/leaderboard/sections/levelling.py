"""Whether each combination levelled off within its budget, by a rule fixed before the run.

The rule: per stratum (map or family) x combination, the IQM over runs of each run's mean
success rate in the last tenth of its epochs is within :data:`TOLERANCE` of the same IQM
for the tenth before it. A budget below the paper's is read only where this holds.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from perdpp.bench import stats
from perdpp.bench.leaderboard import replay
from perdpp.bench.leaderboard.format import pct, table
from perdpp.bench.leaderboard.model import FigureDir, Page

#: Largest change, in success rate, between the last two tenths of the epochs that counts as level.
TOLERANCE = 0.02


def tenths(run: dict[str, Any]) -> tuple[float, float] | None:
    """Mean ``success_rate`` of the run's second-to-last and last tenth of epochs; None below 2 epochs."""
    rates = [float(e.get("success_rate") or 0.0) for e in run["result"].get("curve") or []]
    n = len(rates)
    if n < 2:
        return None
    k = max(1, n // 10)
    return float(np.mean(rates[n - 2 * k : n - k])), float(np.mean(rates[n - k :]))


def levelled(runs: list[dict[str, Any]]) -> tuple[float, float, bool] | None:
    """(IQM of the tenth before, IQM of the last tenth, within tolerance) over ``runs``; None without curves."""
    pairs = [t for t in (tenths(r) for r in runs) if t is not None]
    if not pairs:
        return None
    before, last = stats.iqm([p[0] for p in pairs]), stats.iqm([p[1] for p in pairs])
    return before, last, abs(last - before) <= TOLERANCE + 1e-12


def _span(first: int, last: int) -> str:
    return f"epoch {first}" if first == last else f"epochs {first}-{last}"


def section(page: Page, figs: FigureDir) -> list[str]:
    """Nothing unless the page compares two or more samplers."""
    if not replay.is_crossing(page.runs):
        return []
    strata = replay.strata(page.maps)
    rows, flat = [], 0
    for (step, sampler), rs in replay.cells(page.runs).items():
        for s in strata:
            got = levelled([r for r in rs if replay.stratum_of(r["map"]) == s])
            if got is None:
                continue
            before, last, ok = got
            flat += ok
            rows.append(
                [s, step, sampler, pct(before), pct(last), f"{100 * (last - before):+.1f}", "yes" if ok else "**no**"]
            )
    if not rows:
        return []
    epochs = max(len(r["result"].get("curve") or []) for r in page.runs)
    k = max(1, epochs // 10)
    return [
        "## Levelled off? (rule fixed before the run)",
        "",
        f"Rule: per map or family and combination, the IQM over runs of the mean success rate in the last tenth of "
        f"the epochs (here {_span(epochs - k + 1, epochs)}) is within {100 * TOLERANCE:g} points of the same IQM "
        f"for the tenth before it ({_span(epochs - 2 * k + 1, epochs - k)}). Where it does not hold, the budget "
        f"ended before the learning did and that cell's final success understates what the combination reaches. "
        f"**{flat} of {len(rows)}** levelled off.",
        "",
        *table(
            [
                "map / family",
                "step mechanism",
                "sampler",
                "tenth before (IQM %)",
                "last tenth (IQM %)",
                "change (points)",
                "levelled off",
            ],
            rows,
        ),
        "",
    ]
