"""Transfer: each trained agent run greedily on held-out maps of its own family, against their oracles.

Success is the share of the family's held-out maps the greedy policy solves from their start;
path length is reported as moves over the oracle's shortest path (1.00 is optimal), over the
solved (map, run) pairs. Held-out maps of other families are shown apart, as exploratory.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from perdpp.bench.leaderboard import replay
from perdpp.bench.leaderboard.format import ci_pct, ci_prob, table
from perdpp.bench.leaderboard.model import FigureDir, Page
from perdpp.bench.leaderboard.paper import ordering_verdict
from perdpp.bench.leaderboard.sections.crossing import primary_runs

Pick = Callable[[dict[str, Any], dict[str, Any]], bool]


def own(run: dict[str, Any], rec: dict[str, Any]) -> bool:
    """A held-out record of the run's own family."""
    return replay.stratum_of(rec["map"]) == replay.stratum_of(run["map"])


def other(run: dict[str, Any], rec: dict[str, Any]) -> bool:
    """A held-out record of another family."""
    return not own(run, rec)


def records(run: dict[str, Any], pick: Pick) -> list[dict[str, Any]]:
    return [h for h in run["result"].get("heldout") or [] if pick(run, h)]


def success(run: dict[str, Any], pick: Pick = own) -> float | None:
    """The share of the picked held-out maps solved; None when the run has none."""
    recs = records(run, pick)
    return float(np.mean([float(h["success"]) for h in recs])) if recs else None


def stretch(recs: list[dict[str, Any]]) -> list[float]:
    """Moves over the oracle's shortest path, per solved held-out map."""
    return [
        float(h["length"]) / float(h["optimal_length"])
        for h in recs
        if h.get("success") and h.get("length") is not None and h.get("optimal_length")
    ]


def section(page: Page, figs: FigureDir) -> list[str]:
    """Nothing unless the page compares two or more samplers and its runs have held-out results."""
    runs = [r for r in page.runs if r["result"].get("heldout")]
    if not replay.is_crossing(page.runs) or not runs:
        return []
    by_cell = replay.cells(runs)
    strata = replay.strata(page.maps)
    per_map = sorted({len(records(r, own)) for r in runs})
    lines = [
        "## Transfer to held-out maps of the training family",
        "",
        f"Each trained seed's greedy policy from the start of every held-out map of its own family "
        f"({'/'.join(map(str, per_map))} maps per run; no run trained on any of them). Success: share solved, "
        "IQM % [95% CI] with the bootstrap stratified by family, resampling training maps and seeds. Path: "
        "moves / the oracle's shortest path on the solved maps (mean; 1.00 is optimal).",
        "",
    ]
    rows = []
    for (step, sampler), rs in by_cell.items():
        sc = replay.nested(rs, success)
        cols = [ci_pct(replay.iqm_ci(sc.only([s]), reps=page.reps)) if s in sc.data else "n/a" for s in strata]
        st = stretch([h for r in rs for h in records(r, own)])
        rows.append(
            [
                step,
                sampler,
                len(rs),
                *cols,
                ci_pct(replay.iqm_ci(sc, reps=page.reps)),
                f"{np.mean(st):.2f} ({len(st)})" if st else "n/a",
            ]
        )
    lines += table(["step mechanism", "sampler", "runs", *strata, "all families", "path / oracle (solved pairs)"], rows)
    lines.append("")
    x, y, _ = primary_runs(runs, page)
    if x and y:
        ci = replay.poi(
            replay.nested(x, success, by_step=True), replay.nested(y, success, by_step=True), reps=page.reps
        )
        lines += [
            f"The primary comparison on held-out success (secondary outcome): P({page.declared.primary.x} > "
            f"{page.declared.primary.y}) = {ci_prob(ci)}, {ordering_verdict(ci)}.",
            "",
        ]
    if any(records(r, other) for r in runs):
        rows = []
        for (step, sampler), rs in by_cell.items():
            sc = replay.nested(rs, lambda r: success(r, other))
            rows.append(
                [
                    step,
                    sampler,
                    ci_pct(replay.iqm_ci(sc, reps=page.reps)),
                    ci_pct(replay.iqm_ci(replay.nested(rs, success), reps=page.reps)),
                ]
            )
        lines += [
            "### Held-out maps of the other families (exploratory)",
            "",
            *table(["step mechanism", "sampler", "other families' success IQM %", "own family's success IQM %"], rows),
            "",
        ]
    return lines
