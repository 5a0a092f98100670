"""Held-out generalisation: each trained policy run on maps it never trained on (reported apart)."""

from __future__ import annotations

import numpy as np

from perdpp.bench import stats
from perdpp.bench.leaderboard.format import ci_pct, mean_std, table
from perdpp.bench.leaderboard.model import FigureDir, Page


def section(page: Page, figs: FigureDir) -> list[str]:
    """Nothing when no run has held-out results."""
    rows = [(m, row) for m in page.maps for row in page.rows[m] if any(r["result"].get("heldout") for r in row.runs)]
    if not rows:
        return []
    by_name: dict[str, list[np.ndarray]] = {}
    train: dict[str, list[np.ndarray]] = {}
    eval_maps: set[str] = set()
    for _, row in rows:
        by_name.setdefault(row.name, []).append(row.values("heldout_success"))
        train.setdefault(row.name, []).append(row.values("final_success"))
        for r in row.runs:
            eval_maps |= {h["map"] for h in r["result"].get("heldout") or []}
    body = []
    for name, per_task in by_name.items():
        mat = np.stack(per_task, axis=1) if len({len(t) for t in per_task}) == 1 else np.concatenate(per_task)
        tmat = np.stack(train[name], axis=1) if len({len(t) for t in train[name]}) == 1 else np.concatenate(train[name])
        body.append(
            [
                name,
                sum(len(t) for t in per_task),
                ci_pct(stats.iqm_ci(mat, reps=page.reps)),
                mean_std(np.concatenate(per_task), 100.0),
                ci_pct(stats.iqm_ci(tmat, reps=page.reps)),
            ]
        )
    lines = [
        "## Held-out generalisation (reported apart)",
        "",
        f"Each trained seed's greedy policy run from the start of {len(eval_maps)} held-out maps it never "
        f"trained on ({', '.join(sorted(eval_maps))}); score = share of those maps solved. The bootstrap is "
        "stratified by training map.",
        "",
    ]
    lines += table(
        ["agent + sampler", "runs", "held-out success IQM [95% CI]", "mean +- std", "training-map final success IQM"],
        body,
    )
    lines.append("")
    return lines
