"""The distribution of the elastic step: stored transition lengths d+1 of the elastic rows."""

from __future__ import annotations

import numpy as np

from perdpp.bench import figures
from perdpp.bench.leaderboard import elastic_rule
from perdpp.bench.leaderboard.format import nanmean, table
from perdpp.bench.leaderboard.model import FigureDir, Page


def section(page: Page, figs: FigureDir) -> list[str]:
    hists: dict[str, np.ndarray] = {}
    phases: dict[str, list[tuple[float, float]]] = {}
    for m in page.maps:
        for row in page.rows[m]:
            if row.config("agent.name") != "elastic":
                continue
            for r in row.runs:
                phases.setdefault(row.name, []).append(
                    elastic_rule.early_late(r["result"].get("curve") or [], elastic_rule.run_epochs(r))
                )
                h = np.asarray(r["result"].get("d_hist") or [], dtype=float)
                if h.size == 0:
                    continue
                acc = hists.setdefault(row.name, np.zeros(0))
                size = max(acc.size, h.size)
                acc = np.pad(acc, (0, size - acc.size)) + np.pad(h, (0, size - h.size))
                hists[row.name] = acc
    if not hists:
        return []
    rows = []
    shares = {}
    for name, h in hists.items():
        total = h.sum()
        share = h / total if total else h
        shares[name] = share.tolist()
        lens = np.arange(1, h.size + 1)
        mean = float((share * lens).sum())
        bucket = [share[0:1].sum(), share[1:2].sum(), share[2:4].sum(), share[4:8].sum(), share[8:].sum()]
        ph = np.array(phases.get(name, [(np.nan, np.nan)]))
        rows.append(
            [
                name,
                f"{mean:.2f}",
                nanmean(ph[:, 0], 2),
                nanmean(ph[:, 1], 2),
                *[f"{100 * b:.1f}" for b in bucket],
                int(total),
            ]
        )
    lines = [
        "## Elastic step length",
        "",
        "Share (%) of stored transitions by length d+1 in env steps, pooled over maps and seeds. "
        "The paper reports long steps early in training that shrink as the buffer fills: the early and "
        "late columns are the mean d+1 stored in the first and last tenth of the epochs (mean over seeds; "
        "per-epoch values: `mean_steps` in `perdpp export`'s curves.csv).",
        "",
    ]
    lines += table(["agent + sampler", "mean d+1", "early", "late", "1", "2", "3-4", "5-8", "9+", "transitions"], rows)
    lines.append("")
    file = figs.file("d_hist.png")
    figures.d_hist_png(file, shares, title=f"Stored transition lengths, {page.name}")
    lines += figs.link("elastic step lengths", file)
    return lines
