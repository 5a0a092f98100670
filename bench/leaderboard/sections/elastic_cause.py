"""The elastic page's account of the collapse: the ``elastic-cause`` experiment's loops table.

Elastic DQN beside fixed n-step and one-step DQN, at two discounts and under the
potential-based reward (the ``elastic-cause`` preset), with :mod:`.loops`'s measures.
Shown when the store holds that experiment.
"""

from __future__ import annotations

from perdpp.bench.leaderboard.model import FigureDir, Page
from perdpp.bench.leaderboard.sections import loops


def section(page: Page, figs: FigureDir) -> list[str]:
    cause = page.meta.get("cause_page")
    if cause is None:
        return []
    body = loops.section(cause, figs)
    if not body:
        return []
    runs = cause.runs
    seeds = sorted({int(r["seed"]) for r in runs})
    lines = [
        "## Why Elastic DQN collapses",
        "",
        f"From the `elastic-cause` experiment ({len(runs)} runs, seeds {seeds[0]}-{seeds[-1]}; made by "
        "`perdpp bench --preset elastic-cause`; its own page is `elastic-cause.md`): Elastic DQN at the "
        "Table 3.1 reading (the configuration that collapses) and at its default (the section 2.4 reading) "
        "beside fixed n-step DQN (n = 2, 3, 4) and one-step DQN, with uniform replay at gamma 0.9 and 0.8, "
        "and the Table 3.1 reading under the potential-based reward (`env.reward=potential`).",
        "",
    ]
    lines += _summary(cause)
    return lines + body[2:]  # its own heading (and the blank line after it) replaces the loops section's


def _summary(cause: Page) -> list[str]:
    """One computed line: the share of looping greedy rollouts per learner and discount, pooled over maps."""
    pooled: dict[tuple[str, float], list[float]] = {}
    for m in cause.maps:
        for row in cause.rows[m]:
            for r in row.runs:
                curve = r["result"].get("curve") or []
                tail = curve[-max(1, len(curve) // 10) :]
                if not tail or "greedy_cycle" not in tail[-1]:
                    continue
                gamma = float(r["config"].get("agent.gamma"))
                pooled.setdefault((_learner(r["config"]), gamma), []).append(
                    sum(bool(e.get("greedy_cycle")) for e in tail) / len(tail)
                )
    if not pooled:
        return []
    parts = [f"{name} at gamma {g:g}: {100 * sum(v) / len(v):.0f}%" for (name, g), v in sorted(pooled.items())]
    return [
        "Share of end-of-epoch greedy rollouts from the start that loop in the last tenth of training, "
        "pooled over maps and seeds: " + "; ".join(parts) + ".",
        "",
    ]


def _learner(cfg: dict) -> str:
    name = str(cfg.get("agent.name"))
    if name == "nstep":
        name = f"{cfg.get('agent.n_step')}-step"
    elif name == "elastic":
        name = f"elastic ({cfg.get('elastic.rule')})"
    if cfg.get("env.reward") == "potential":
        name += " with the potential reward"
    return name
