"""One part per map: every row's final success, convergence, greedy paths and speed, with curves and paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perdpp.bench import figures, stats
from perdpp.bench.leaderboard.curves import success_bands
from perdpp.bench.leaderboard.format import ci_num, ci_pct, map_title, mean_std, nanmean, slug, table
from perdpp.bench.leaderboard.model import FigureDir, Page


def section(page: Page, figs: FigureDir) -> list[str]:
    lines: list[str] = []
    for m in page.maps:
        lines += map_part(page, m, figs)
    return lines


def map_part(page: Page, m: str, figs: FigureDir) -> list[str]:
    """The heading, table and figures of map ``m``."""
    rows = page.rows[m]
    opt_len = rows[0].runs[0]["result"].get("optimal_length")
    opt_turns = rows[0].runs[0]["result"].get("optimal_turns")
    lines = [f"## {map_title(m)}", "", f"Oracle's shortest path: {opt_len} moves, {opt_turns} turns.", ""]
    body = []
    for row in rows:
        fs, ce = row.values("final_success"), row.values("convergence_epoch")
        greedy = row.values("greedy_success")
        best_len, best_turns = row.values("best_path_length"), row.values("best_turns")
        found = ~np.isnan(best_len)
        if found.any():
            i = int(np.nanargmin(np.where(found, best_len + best_turns / 1000.0, np.inf)))
            best = f"{int(best_len[i])} / {int(best_turns[i])} ({int(found.sum())}/{len(found)} seeds)"
        else:
            best = f"none (0/{len(found)} seeds)"
        sps, wall = row.values("steps_per_s"), row.values("wall_s")
        body.append(
            [
                row.name,
                len(row.runs),
                ci_pct(stats.iqm_ci(fs, reps=page.reps)),
                mean_std(fs, 100.0),
                ci_num(stats.iqm_ci(ce, reps=page.reps)),
                mean_std(ce),
                f"{int(np.nansum(greedy))}/{len(greedy)}",
                best,
                f"{opt_len} / {opt_turns}",
                nanmean(sps, 0),
                nanmean(wall, 1),
            ]
        )
    lines += table(
        [
            "agent + sampler",
            "seeds",
            "final success IQM [95% CI]",
            "mean +- std",
            "convergence epoch IQM [95% CI]",
            "mean +- std",
            "greedy success",
            "best path len / turns",
            "optimal len / turns",
            "env steps/s per seed",
            "group wall s",
        ],
        body,
    )
    lines += [
        "",
        "Final success: mean success rate of the last `train.final_window` epochs; convergence epoch: "
        "first epoch reaching it (1-based); greedy success: seeds whose last greedy rollout reached the goal; "
        "best path: shortest successful end-of-epoch greedy rollout over all seeds (moves / turns).",
        "",
    ]
    curve_file = figs.file(f"curves_{slug(m)}.png")
    if curves_figure(page, m, curve_file):
        lines += figs.link(f"success-rate curves on {m}", curve_file)
    path_file = figs.file(f"paths_{slug(m)}.png")
    if paths_figure(page, m, path_file):
        lines += figs.link(f"greedy paths on {m}", path_file)
    return lines


def curves_figure(page: Page, m: str, file: Path) -> bool:
    """Draw the success-rate curves of map ``m``'s rows; False when no run has a curve."""
    series = success_bands(
        {row.name: [r["result"].get("curve") or [] for r in row.runs] for row in page.rows[m]}, page.reps
    )
    if not series:
        return False
    figures.curves_png(
        file,
        series,
        title=f"Success rate per epoch, {m} (IQM over seeds, 95% CI)",
        note="success rate = share of the epoch's episodes that reached the goal (exploration on)",
    )
    return True


def paths_figure(page: Page, m: str, file: Path) -> bool:
    """Draw each row's best greedy path and the oracle's on map ``m``; False when the map cannot be loaded."""
    from perdpp import envs

    try:
        maze = envs.load_map(m)
    except ValueError:
        return False
    paths: dict[str, list[list[int]]] = {}
    for row in page.rows[m]:
        best = None
        for r in row.runs:
            res = r["result"]
            if res.get("best_path") and (best is None or res["best_path_length"] < best[0]):
                best = (res["best_path_length"], res["best_turns"], res["best_path"], r["seed"])
        if best is not None:
            paths[f"{row.name} s{best[3]}, {best[1]} turns"] = best[2]
    sol = envs.solve(maze)
    # draw_png appends each path's move count to its legend entry.
    paths[f"optimal, {sol.turns} turns"] = [list(c) for c in sol.path]
    figures.paths_png(maze, file, paths, title=f"Best greedy path per agent, {m}")
    return True
