"""Performance profiles of a crossing as a table: the share of runs above each final-success threshold.

A run-score distribution (rliable) pooled over maps or families, one row per combination,
with the stratified bootstrap's 95% interval on the page's figure
(:mod:`.aggregate` draws it); the table gives the points.
"""

from __future__ import annotations

import numpy as np

from perdpp.bench.leaderboard import replay
from perdpp.bench.leaderboard.format import table
from perdpp.bench.leaderboard.model import FigureDir, Page
from perdpp.bench.leaderboard.sections.transfer import success

#: The thresholds tabulated, as rates.
TAUS: tuple[float, ...] = tuple(round(0.1 * k, 1) for k in range(1, 10))


def shares(values: np.ndarray, taus: tuple[float, ...] = TAUS) -> list[float]:
    """The share of ``values`` strictly above each threshold."""
    v = np.asarray(values, dtype=float)
    v = v[~np.isnan(v)]
    return [float((v > t).mean()) if v.size else float("nan") for t in taus]


def section(page: Page, figs: FigureDir) -> list[str]:
    """Nothing unless the page compares two or more samplers."""
    if not replay.is_crossing(page.runs):
        if replay.is_crossing(page.gym):
            return [
                "## Performance profiles",
                "",
                "Not drawn for Gymnasium tasks: a profile pools runs over tasks, and returns are on each task's own "
                "scale (the suite defines no normalised score for them).",
                "",
            ]
        return []
    by_cell = replay.cells(page.runs)
    head = ["step mechanism", "sampler", "runs", *(f"> {t:g}" for t in TAUS)]
    lines = [
        "## Performance profiles",
        "",
        "Share (%) of runs whose final success exceeds each threshold, all maps or families pooled (the curves "
        "with their bands: the aggregate section's figure).",
        "",
    ]
    rows = []
    for (step, sampler), rs in by_cell.items():
        vals = replay.nested(rs, replay.final).pooled()
        rows.append([step, sampler, len(vals), *(f"{100 * s:.0f}" for s in shares(vals))])
    lines += [*table(head, rows), ""]
    held = {k: replay.nested(rs, success).pooled() for k, rs in by_cell.items()}
    if any(v.size for v in held.values()):
        rows = [
            [step, sampler, len(v), *(f"{100 * s:.0f}" if s == s else "n/a" for s in shares(v))]
            for (step, sampler), v in held.items()
        ]
        lines += ["Held-out success of the own family's maps, the same way:", "", *table(head, rows), ""]
    return lines
