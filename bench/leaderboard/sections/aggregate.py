"""The aggregate over maps: IQM of per-map normalised scores, pooled raw IQM, performance profiles."""

from __future__ import annotations

import numpy as np

from perdpp.bench import figures, stats
from perdpp.bench.leaderboard.format import ci_num, ci_pct, table
from perdpp.bench.leaderboard.model import FigureDir, Page


def section(page: Page, figs: FigureDir) -> list[str]:
    """Over the rows that every map has; nothing when none does."""
    names = page.row_names()
    complete = [n for n in names if all(page.row(m, n) is not None for m in page.maps)]
    if not complete:
        return []
    lows, highs = [], []
    for m in page.maps:
        allv = np.concatenate([page.row(m, n).values("final_success") for n in complete])
        lows.append(float(np.nanmin(allv)))
        highs.append(float(np.nanmax(allv)))
    rows = []
    profiles: dict[str, stats.Profile] = {}
    taus = np.linspace(0.0, 1.0, 101)
    for n in complete:
        per_task = [page.row(m, n).values("final_success") for m in page.maps]
        agg = stats.aggregate_iqm(per_task, lows, highs, reps=page.reps)
        pooled = stats.iqm_ci(np.concatenate(per_task), reps=page.reps)
        mat = page.matrix(n, "final_success", page.maps)
        profiles[n] = stats.performance_profile(
            mat if mat is not None else np.concatenate(per_task), taus, reps=min(page.reps, 2000)
        )
        rows.append([n, ci_num(agg, 2), ci_pct(pooled)])
    lines = [
        f"## Aggregate over {len(page.maps)} map{'s' if len(page.maps) > 1 else ''}",
        "",
        "Normalised score: per map, (final success - lowest run on that map) / (highest run - lowest run), "
        "over the runs of every row below; its IQM pools all maps with the bootstrap stratified by map.",
        "",
    ]
    lines += table(["agent + sampler", "IQM of normalised scores [95% CI]", "IQM of raw final success %"], rows)
    lines.append("")
    prof_file = figs.file("profile.png")
    figures.profile_png(prof_file, profiles, title=f"Performance profiles, {page.name} (all maps)")
    lines += figs.link("performance profiles", prof_file)
    return lines
