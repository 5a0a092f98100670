"""The elastic page's results per configuration and map: success, the step-length test, cap and clustering shares."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from perdpp.bench import stats
from perdpp.bench.leaderboard import elastic_rule
from perdpp.bench.leaderboard.format import ci_pct, ci_prob, table
from perdpp.bench.leaderboard.model import FigureDir, Page

#: What a missing value (a key an older run's curve lacks) reads as.
MISSING = "–"


def section(page: Page, figs: FigureDir) -> list[str]:
    groups = elastic_rule.groups(page.runs)
    if not groups:
        return []
    results = elastic_rule.tests(page.runs, reps=page.reps)
    body = []
    for (s, sampler), by_map in results.items():
        for m in sorted(by_map, key=elastic_rule.map_order(page)):
            runs = groups[(s, sampler)][m]
            t = by_map[m]
            final = np.array(
                [r["result"]["final_success"] for r in runs if r["result"].get("final_success") is not None],
                dtype=float,
            )
            success = ci_pct(stats.iqm_ci(final, reps=page.reps)) if final.size else MISSING
            verdict = MISSING if t.prob is None else ("**pass**" if t.passed else "fail")
            body.append(
                [
                    s.rule,
                    s.noise,
                    s.max_d,
                    sampler,
                    m,
                    len(runs),
                    success,
                    _num(t.early, 2),
                    _num(t.late, 2),
                    MISSING if t.prob is None else ci_prob(t.prob),
                    verdict,
                    _num(seed_means(runs, "cap_share"), 1, 100),
                    _num(seed_means(runs, "noise_share"), 1, 100),
                    _num(seed_means(runs, "clusters"), 1),
                ]
            )
    lines = [
        "## Per configuration and map",
        "",
        "Final success: IQM over seeds with its 95% stratified-bootstrap CI (%). m_early, m_late: the mean "
        "over seeds of the step-length test's windows (d+1 in env steps). At cap: share (%) of the stored "
        "transitions whose length is the cap; noise: share (%) of HDBSCAN's labels "
        "that are noise (`noise_share`); "
        "clusters: HDBSCAN's cluster count (`clusters`); each the mean over seeds of a seed's mean over epochs. "
        f"{MISSING}: the runs' curves do not record it. Success is shown, never used to choose.",
        "",
    ]
    lines += table(
        [
            "rule",
            "noise",
            "max_d",
            "sampler",
            "map",
            "seeds",
            "final success IQM [95% CI]",
            "m_early",
            "m_late",
            "P(early > late) [95% CI]",
            "test",
            "at cap %",
            "noise %",
            "clusters",
        ],
        body,
    )
    lines.append("")
    return lines


def seed_means(runs: Sequence[Mapping[str, Any]], key: str, span: range | None = None) -> np.ndarray:
    """Each run's mean of curve ``key`` over ``span`` (NaN where it has none)."""
    return np.array([elastic_rule.curve_mean(r["result"].get("curve") or [], key, span) for r in runs])


def _num(values: np.ndarray, digits: int, scale: float = 1.0) -> str:
    """The mean of the values present, times ``scale``; :data:`MISSING` when none is."""
    arr = np.asarray(values, dtype=float)
    arr = arr[~np.isnan(arr)]
    return f"{scale * float(arr.mean()):.{digits}f}" if arr.size else MISSING
