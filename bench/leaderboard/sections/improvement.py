"""Probability of improvement of PDED over DQN and over Elastic DQN, per map and over all maps."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from perdpp.bench import stats
from perdpp.bench.leaderboard.format import ci_prob, table
from perdpp.bench.leaderboard.model import FigureDir, Page, split_name
from perdpp.bench.leaderboard.paper import ordering_verdict

#: The rows PDED is compared with.
RIVALS = ("dqn+uniform", "elastic+uniform")


def section(page: Page, figs: FigureDir) -> list[str]:
    """With sweep variants, each PDED variant is compared with the same variant of the
    rival when there is one, else with the rival's plain row."""
    names = page.row_names()
    pairs = []
    for target in names:
        label, variant = split_name(target)
        if label != "pded":
            continue
        for rival_label in RIVALS:
            same = f"{rival_label} [{variant}]" if variant else rival_label
            rival = same if same in names else (rival_label if rival_label in names else None)
            if rival is not None:
                pairs.append((target, rival))
    if not pairs:
        return []
    lines = [
        "## Probability of improvement",
        "",
        "P(X > Y): the chance that a random seed of X ends with a higher final success than a random seed "
        "of Y (ties count half), with its 95% stratified-bootstrap CI; 0.5 means no difference. "
        "Convergence: the chance X reaches its final level in fewer epochs (a seed that never succeeds counts "
        "as slowest).",
        "",
    ]
    rows = []
    for target, rival in pairs:
        for m in [*page.maps, "all maps"]:
            maps = page.maps if m == "all maps" else [m]
            x = page.matrix(target, "final_success", maps)
            y = page.matrix(rival, "final_success", maps)
            if x is None or y is None:
                continue
            poi = stats.probability_of_improvement(x, y, reps=page.reps)
            xe = epochs_to_converge(page, target, maps)
            ye = epochs_to_converge(page, rival, maps)
            poe = stats.probability_of_improvement(-xe, -ye, reps=page.reps)  # fewer epochs is better
            rows.append([f"{target} vs {rival}", m, ci_prob(poi), ordering_verdict(poi), ci_prob(poe)])
    lines += table(["comparison", "map", "P(first better final success)", "reading", "P(first converges sooner)"], rows)
    lines.append("")
    return lines


def epochs_to_converge(page: Page, name: str, maps: Sequence[str]) -> np.ndarray:
    """Convergence epochs, with a run that never succeeded counted as never converging.

    By the paper's definition a run stuck at 0% "converges" in epoch 1; for a
    comparison of speed it is the slowest possible, so it gets epochs + 1.
    """
    ep = page.matrix(name, "convergence_epoch", maps)
    fs = page.matrix(name, "final_success", maps)
    never = float(max(int(page.row(m, name).config("train.epochs") or 0) for m in maps) + 1)
    return np.where(fs > 0, ep, never)
