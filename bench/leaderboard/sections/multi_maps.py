"""The multi-agent cells (``env.kind = "multi"``): per task, joint and per-agent success against the bound."""

from __future__ import annotations

from typing import Any

from perdpp.bench import figures
from perdpp.bench.leaderboard.curves import success_bands
from perdpp.bench.leaderboard.format import slug
from perdpp.bench.leaderboard.model import FigureDir, Page
from perdpp.bench.leaderboard.multi_tables import ABOUT, Groups, group_rows, map_tables


def page_groups(page: Page) -> Groups:
    """The page's multi-agent results grouped by (task, row), the row named as the store names it."""
    rows = []
    for r in page.multi:
        name = f"{r['label']} [{r['variant']}]" if r["variant"] else r["label"]
        rows.append({**r["result"], "row_label": name})
    return group_rows(rows)


def section(page: Page, figs: FigureDir) -> list[str]:
    """Nothing when the page has no multi-agent run."""
    if not page.multi:
        return []

    def figure(task: str, by_row: dict[str, list[dict[str, Any]]]) -> list[str]:
        file = figs.file(f"multi_curves_{slug(task)}.png")
        series = success_bands({name: [r.get("curve") or [] for r in runs] for name, runs in by_row.items()}, page.reps)
        if not series:
            return []
        figures.curves_png(
            file,
            series,
            title=f"Joint success rate per epoch, {task} (IQM over seeds, 95% CI)",
            note="joint success = share of the epoch's joint episodes in which every agent "
            "reached its goal (exploration on)",
        )
        return figs.link(f"joint success curves on {task}", file)

    window = page.multi[0]["result"].get("config", {}).get("train.final_window")
    lines = [
        "## Multi-agent maze",
        "",
        ABOUT + f" Final joint success: mean joint success rate of the last {window} "
        "epochs (exploration included); per-agent success: share of agent-episodes that reached their goal; "
        "conflicts: moves another agent blocked (same target or swap); greedy: the rollout after the last epoch.",
        "",
    ]
    return lines + map_tables(page_groups(page), page.reps, level="###", figure=figure)
