"""The multi-agent tables, shared by the store page's multi-agent sections and the stand-alone page.

Rows are grouped by (task, agent + sampler); the task is the result's ``map`` (a
letters map's name, or ``<map>+k<K>@<placement seed>`` for placed agents). The
statistics are the single-agent tables': IQM with 95% stratified-bootstrap CIs
over seeds, mean +- std of the values present beside it (:mod:`.format`), and
PDED's probability of improvement over each other row of a task.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from perdpp.bench import stats
from perdpp.bench.leaderboard.format import ci_num, ci_prob, dash, mean_present, mean_std, nanmean, pct

#: ``figure(task, {row label: results})`` -> markdown lines (a figure link) placed under a task's tables.
Figure = Callable[[str, dict[str, list[dict[str, Any]]]], list[str]]

Groups = dict[tuple[str, str], list[dict[str, Any]]]

ABOUT = (
    "Parameter-shared agents (one Q-network and one replay buffer per seed; every agent's transitions go "
    "into it; the agent's identity is part of its observation) on the PettingZoo multi-agent maze "
    "(`envs.multi`). Joint success = every agent reached its own goal in that episode."
)


def row_label(r: dict[str, Any]) -> str:
    """A result's row: its ``row_label`` when set (store pages), else agent + sampler as the CLI names them."""
    if r.get("row_label"):
        return str(r["row_label"])
    agent = str(r["agent"])
    return agent if agent == "pded" else f"{agent}+{r['sampler']}"


def group_rows(rows: Iterable[dict[str, Any]]) -> Groups:
    """(task, row label) -> that row's results in seed order, in first-seen order."""
    groups: Groups = {}
    for r in rows:
        groups.setdefault((str(r["map"]), row_label(r)), []).append(r)
    for g in groups.values():
        g.sort(key=lambda r: int(r["seed"]))
    return groups


def _values(g: list[dict[str, Any]], key: str) -> np.ndarray:
    """One field of every result of a row as floats (None: NaN, left out of means)."""
    return np.asarray([r[key] for r in g], dtype=float)


def map_tables(groups: Groups, reps: int, level: str = "##", figure: Figure | None = None) -> list[str]:
    """One heading per task: the row table, PDED's probability of improvement over each other row."""
    lines: list[str] = []
    for mp in dict.fromkeys(m for m, _ in groups):
        rows_here = {lab: g for (m, lab), g in groups.items() if m == mp}
        g0 = next(iter(rows_here.values()))[0]
        lines += [
            f"{level} {mp} ({g0['k']} agents)",
            "",
            f"Sum of the agents' individual shortest paths (a lower bound for any joint plan): "
            f"{g0['sum_optimal_length']} moves.",
            "",
            "| agent + sampler | seeds | final joint success IQM [95% CI] | mean +- std | per-agent success % | "
            "conflicts / episode | greedy joint success | greedy sum of paths (mean) | best sum of paths | "
            "lower bound | env steps/s per seed |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for lab, g in rows_here.items():
            joint = _values(g, "final_joint_success")
            sums = mean_present(_values(g, "sum_path_length"))  # over the seeds whose rollout was a joint success
            bests = [r["best_sum_path_length"] for r in g if r["best_sum_path_length"] is not None]
            lines.append(
                f"| {lab} | {len(g)} | {ci_num(stats.iqm_ci(joint[:, None] * 100, reps=reps))} | "
                f"{mean_std(joint, 100)} | {pct(mean_present(_values(g, 'final_agent_success')))} | "
                f"{nanmean(_values(g, 'final_conflicts_per_episode'), 2)} | "
                f"{sum(bool(r['greedy_joint_success']) for r in g)}/{len(g)} | "
                f"{'-' if sums != sums else f'{sums:.1f}'} | {min(bests) if bests else '-'} | "
                f"{g0['sum_optimal_length']} | {nanmean(_values(g, 'steps_per_s'), 0)} |"
            )
        if "pded" in rows_here and len(rows_here) > 1:
            lines += ["", "| comparison | P(PDED better final joint success) [95% CI] |", "|---|---|"]
            x = _values(rows_here["pded"], "final_joint_success")[:, None]
            for lab, g in rows_here.items():
                if lab == "pded":
                    continue
                y = _values(g, "final_joint_success")[:, None]
                poi = stats.probability_of_improvement(x, y, reps=reps)
                lines.append(f"| pded vs {lab} | {ci_prob(poi)} |")
        lines.append("")
        if figure is not None:
            lines += figure(mp, rows_here)
    return lines


def seed_table(groups: Groups, title: str = "## Every seed") -> list[str]:
    """One line per seed: joint and per-agent success, conflicts, the greedy rollout's paths."""
    lines = [
        title,
        "",
        "| map | agent + sampler | seed | final joint % | per-agent % | conflicts / ep | greedy joint | "
        "greedy path per agent | best sum | convergence epoch |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (mp, lab), g in groups.items():
        for r in g:
            per_agent = ", ".join(dash(p) for p in r["path_lengths"])
            lines.append(
                f"| {mp} | {lab} | {r['seed']} | {pct(r['final_joint_success'])} | "
                f"{pct(r['final_agent_success'])} | {r['final_conflicts_per_episode']:.2f} | "
                f"{'yes' if r['greedy_joint_success'] else 'no'} | {per_agent} | {dash(r['best_sum_path_length'])} | "
                f"{r['convergence_epoch']} |"
            )
    lines.append("")
    return lines
