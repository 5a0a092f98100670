"""The appendix: every single-agent seed's numbers."""

from __future__ import annotations

from perdpp.bench.leaderboard.format import pct, table
from perdpp.bench.leaderboard.model import FigureDir, Page


def section(page: Page, figs: FigureDir) -> list[str]:
    """Nothing when the page has no single-agent run."""
    if not page.runs:
        return []
    lines = ["## Every seed", ""]
    rows = []
    for m in page.maps:
        for row in page.rows[m]:
            for r in sorted(row.runs, key=lambda r: r["seed"]):
                res = r["result"]
                best = (
                    f"{res['best_path_length']} / {res['best_turns']}"
                    if res.get("best_path_length") is not None
                    else "-"
                )
                rows.append(
                    [
                        m,
                        row.name,
                        r["seed"],
                        pct(float(res.get("final_success") or 0.0)),
                        res.get("convergence_epoch"),
                        "yes" if res.get("greedy_success") else "no",
                        best,
                        f"{float(res.get('wall_s') or 0.0):.1f}",
                        f"`{r['git_commit'][:8]}`",
                    ]
                )
    lines += table(
        [
            "map",
            "agent + sampler",
            "seed",
            "final success %",
            "convergence epoch",
            "greedy success",
            "best path len / turns",
            "group wall s",
            "commit",
        ],
        rows,
    )
    lines.append("")
    return lines
