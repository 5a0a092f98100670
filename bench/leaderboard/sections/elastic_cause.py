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
    lines = ["## Why Elastic DQN collapses", "",
             f"From the `elastic-cause` experiment ({len(runs)} runs, seeds {seeds[0]}-{seeds[-1]}; made by "
             "`perdpp bench --preset elastic-cause`; its own page is `elastic-cause.md`): Elastic DQN at the "
             "Table 3.1 reading (the configuration that collapses) and at its default (the section 2.4 reading) "
             "beside fixed n-step DQN (n = 2, 3, 4) and one-step DQN, with uniform replay at gamma 0.9 and 0.8, "
             "and the Table 3.1 reading under the potential-based reward (`env.reward=potential`).", ""]
    return lines + body[1:]  # its own heading replaces the loops section's
