"""The Gymnasium-task cells (``env.kind = "gym"``): per task, the final episode return of each row, and every seed.

A row is one (label, variant) on one Gymnasium id (the run's ``map``). The score is
``final_return`` (``agents.gym_result.GymRunResult``): IQM with its 95% stratified-bootstrap
CI over the seeds that have one (a seed whose last window ended no episode has none and
is counted apart), mean +- std beside it, as the maze tables.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from perdpp.bench import stats
from perdpp.bench.leaderboard.format import ci_num, mean_std, nanmean
from perdpp.bench.leaderboard.model import FigureDir, Page


def _groups(page: Page) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """task -> row name -> that row's runs in seed order, tasks and rows in first-seen order."""
    out: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for r in page.gym:
        name = f"{r['label']} [{r['variant']}]" if r["variant"] else r["label"]
        out.setdefault(str(r["map"]), {}).setdefault(name, []).append(r)
    for rows in out.values():
        for runs in rows.values():
            runs.sort(key=lambda r: int(r["seed"]))
    return out


def _values(runs: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([np.nan if r["result"].get(key) is None else float(r["result"][key]) for r in runs])


def _num(v: object) -> str:
    return "n/a" if v is None else f"{float(v):.2f}"  # type: ignore[arg-type]


def section(page: Page, figs: FigureDir) -> list[str]:
    """Nothing when the page has no Gymnasium-task run."""
    if not page.gym:
        return []
    window = page.gym[0]["config"].get("train.final_window")
    lines = [
        "## Gymnasium tasks",
        "",
        f"Final return: per seed, the mean over the last {window} epochs of each epoch's mean return of the "
        "training episodes that ended in it (exploration included; epochs that ended none are left out); "
        "episodes end at the id's registered time limit. Last-100 return: the mean return of the seed's last "
        "100 training episodes (CleanRL's and the MinAtar paper's score). Greedy return: one greedy episode from "
        "the seed's "
        "fixed evaluation reset after the last epoch; best: the highest over the epochs.",
        "",
    ]
    seed_lines = [
        "### Every seed (Gymnasium tasks)",
        "",
        "| task | agent + sampler | seed | final return | episodes in window | last-100 return | greedy return | "
        "best greedy | best epoch |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task, rows in _groups(page).items():
        limit = rows[next(iter(rows))][0]["result"].get("max_episode_steps")
        lines += [
            f"### {task} ({'no time limit' if limit is None else f'time limit {limit} steps'})",
            "",
            "| agent + sampler | seeds | final return IQM [95% CI] | mean +- std | seeds without a return | "
            "last-100 return IQM [95% CI] | greedy return (mean) | best greedy return (mean) | env steps/s per seed |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for name, runs in rows.items():
            fin = _values(runs, "final_return")
            present = fin[~np.isnan(fin)]
            iqm = ci_num(stats.iqm_ci(present[:, None], reps=page.reps)) if present.size else "n/a"
            last = _values(runs, "last100_return")
            last = last[~np.isnan(last)]
            iqm_last = ci_num(stats.iqm_ci(last[:, None], reps=page.reps)) if last.size else "n/a"
            lines.append(
                f"| {name} | {len(runs)} | {iqm} | {mean_std(fin)} | {int(np.isnan(fin).sum())} | {iqm_last} | "
                f"{nanmean(_values(runs, 'greedy_return'), 1)} | {nanmean(_values(runs, 'best_greedy_return'), 1)} | "
                f"{nanmean(_values(runs, 'steps_per_s'), 0)} |"
            )
            for r in runs:
                res = r["result"]
                f = res.get("final_return")
                seed_lines.append(
                    f"| {task} | {name} | {r['seed']} | {'n/a' if f is None else f'{f:.1f}'} | "
                    f"{res.get('final_episodes')} | {_num(res.get('last100_return'))} | {res.get('greedy_return')} | "
                    f"{res.get('best_greedy_return')} | "
                    f"{res.get('best_epoch')} |"
                )
        lines.append("")
    return lines + seed_lines + [""]
