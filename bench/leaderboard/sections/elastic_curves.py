"""The elastic page's diagnostics as curves: per configuration and map, means over buckets of a tenth of the epochs."""

from __future__ import annotations

import numpy as np

from perdpp.bench import figures, stats
from perdpp.bench.leaderboard import elastic_rule
from perdpp.bench.leaderboard.format import table
from perdpp.bench.leaderboard.model import FigureDir, Page
from perdpp.bench.leaderboard.sections.elastic_configs import MISSING, seed_means

#: Curve key, what the row says, decimals, scale (100: shown in %).
DIAGNOSTICS: tuple[tuple[str, str, int, float], ...] = (
    ("mean_steps", "mean stored length d+1", 2, 1.0),
    ("cap_share", "stored at the cap (%)", 1, 100.0),
    ("q_mean_abs", "mean abs Q", 2, 1.0),
    ("q_max_abs", "max abs Q", 2, 1.0),
    ("td_mean_abs", "mean abs TD error", 3, 1.0),
    ("target_gap", "mean abs (Q online - Q target)", 3, 1.0),
    ("loss", "loss", 4, 1.0),
    ("success_rate", "success rate (%)", 1, 100.0),
    ("mean_return", "mean return", 1, 1.0),
    ("greedy_cycle", "greedy rollout loops (% of seeds)", 1, 100.0),
)
#: Buckets per run: each a tenth of the epochs.
BUCKETS = 10


def buckets(epochs: int, n: int = BUCKETS) -> list[range]:
    """``epochs`` (1-based) cut into ``n`` consecutive spans as equal as they go (fewer when there are fewer epochs)."""
    parts = np.array_split(np.arange(1, epochs + 1), min(n, epochs)) if epochs > 0 else []
    return [range(int(p[0]), int(p[-1]) + 1) for p in parts]


def section(page: Page, figs: FigureDir) -> list[str]:
    groups = elastic_rule.groups(page.runs)
    if not groups:
        return []
    choice = elastic_rule.page_choice(page)
    lines = [
        "## Diagnostics over training",
        "",
        f"Per configuration and map: each quantity's mean over seeds of a seed's mean over each tenth of the "
        "epochs. The stored length and the share at the cap leave out epochs that stored nothing; the greedy "
        "loop row is the share of seeds whose greedy rollout from the start loops (curve key `greedy_cycle`). "
        f"{MISSING}: the runs' curves do not record it (every epoch's values: `perdpp export --csv`'s "
        "curves.csv, from a store holding the runs).",
        "",
    ]
    for key in groups:
        setting, sampler = key
        by_map = groups[key]
        tags = [
            t
            for t, hit in (
                ("the default", setting == choice.setting),
                ("Table 3.1 reading", setting == elastic_rule.TABLE_3_1),
            )
            if hit
        ]
        title = f"{setting.text()}, sampler {sampler}" + (f" ({', '.join(tags)})" if tags else "")
        epochs = max(
            elastic_rule.epoch_count(r["result"].get("curve") or [], elastic_rule.run_epochs(r))
            for runs in by_map.values()
            for r in runs
        )
        spans = buckets(epochs)
        body = []
        for m in sorted(by_map, key=elastic_rule.map_order(page)):
            runs = by_map[m]
            for curve_key, what, digits, scale in DIAGNOSTICS:
                cells = []
                for span in spans:
                    vals = seed_means(runs, curve_key, span)
                    vals = vals[~np.isnan(vals)]
                    cells.append(f"{scale * float(vals.mean()):.{digits}f}" if vals.size else MISSING)
                body.append([m, what, *cells])
        header = ["map", "quantity", *(f"{s.start}-{s.stop - 1}" if len(s) > 1 else str(s.start) for s in spans)]
        lines += [f"<details><summary>{title}</summary>", ""]
        lines += table(header, body)
        lines += ["", "</details>", ""]
    lines += _figures(page, figs, groups, choice.setting)
    return lines


def _figures(page: Page, figs: FigureDir, groups: dict, chosen: elastic_rule.Setting) -> list[str]:
    """Per map: the mean stored length per epoch of the default and of the Table 3.1 reading, each sampler."""
    lines: list[str] = []
    shown = [k for k in groups if k[0] in (chosen, elastic_rule.TABLE_3_1)]
    for m in sorted({m for k in shown for m in groups[k]}, key=elastic_rule.map_order(page)):
        series = {}
        for setting, sampler in shown:
            runs = groups[(setting, sampler)].get(m)
            if runs:
                tag = "default" if setting == chosen else "Table 3.1"
                if setting == chosen == elastic_rule.TABLE_3_1:
                    tag = "default = Table 3.1"
                series[f"{setting.text()}, {sampler} ({tag})"] = _band(runs, page.reps)
        series = {k: v for k, v in series.items() if v is not None}
        if not series:
            continue
        if not lines:
            lines += ["### Mean stored length per epoch: the default and the Table 3.1 reading", ""]
        file = figs.file(f"steps_{m}.png")
        figures.curves_png(
            file,
            series,
            title=f"Mean stored length d+1 per epoch, {m}",
            ylabel="d+1 (env steps)",
            ylim=None,
            note="mean over seeds, 95% bootstrap band; epochs that stored nothing left out",
        )
        lines += figs.link(f"mean stored length on {m}", file)
    return lines


def _band(runs: list, reps: int) -> figures.Band | None:
    """Mean over seeds of ``mean_steps`` at each epoch with its 95% CI (at most 1000 replicates: read by eye)."""
    xs, point, low, high = [], [], [], []
    epochs = max(elastic_rule.epoch_count(r["result"].get("curve") or [], elastic_rule.run_epochs(r)) for r in runs)
    for e in range(1, epochs + 1):
        vals = seed_means(runs, "mean_steps", range(e, e + 1))
        vals = vals[~np.isnan(vals)]
        if vals.size == 0:
            continue
        ci = stats.mean_ci(vals, reps=min(reps, 1000), seed=e)
        xs.append(float(e))
        point.append(ci.point)
        low.append(ci.low)
        high.append(ci.high)
    return figures.Band(xs, point, low, high) if xs else None
