"""Paper vs this suite: each published value and ordering beside ours, with its verdict."""

from __future__ import annotations

import numpy as np

from perdpp.bench import stats
from perdpp.bench.leaderboard.format import ci_num, ci_prob, map_title, table
from perdpp.bench.leaderboard.model import FigureDir, Page
from perdpp.bench.leaderboard.paper import (
    PAPER,
    PAPER_NAMES,
    PAPER_PROTOCOL,
    PAPER_ROWS,
    ordering_verdict,
    paper_map,
    value_verdict,
)


def section(page: Page, figs: FigureDir) -> list[str]:
    return compare(page)[0]


def compare(page: Page) -> tuple[list[str], dict[str, int]]:
    """The section's lines and the count of each verdict (empty when the page has under two paper rows)."""
    maps = [m for m in page.maps if paper_map(m)]
    present = {k: v for k, v in PAPER_ROWS.items() if any(page.row(m, v) for m in maps)}
    if not maps or len(present) < 2:
        return [], {}
    counts: dict[str, int] = {}
    rows = []
    for m in maps:
        for alg, rname in present.items():
            row = page.row(m, rname)
            if row is None:
                continue
            pub = PAPER[paper_map(m)][alg]
            fs = stats.iqm_ci(row.values("final_success"), reps=page.reps)
            fs_pct = stats.Interval(100 * fs.point, 100 * fs.low, 100 * fs.high)
            v = value_verdict(pub["success"], fs_pct)
            counts[v] = counts.get(v, 0) + 1
            rows.append(
                [map_title(m), PAPER_NAMES[alg], "final success %", f"{pub['success']:.1f}", ci_num(fs_pct), f"**{v}**"]
            )
            ce = stats.iqm_ci(row.values("convergence_epoch"), reps=page.reps)
            rows.append(
                [
                    "",
                    "",
                    "convergence epoch",
                    f"{pub['epoch']:.0f}",
                    ci_num(ce),
                    "not comparable (the paper does not state its epoch length)",
                ]
            )
            counts["not comparable"] = counts.get("not comparable", 0) + 1
            opt_len = row.runs[0]["result"].get("optimal_length")
            for key, what in (("length", "best path length"), ("turns", "best path turns")):
                vals = row.values(f"best_{'path_length' if key == 'length' else 'turns'}")
                vals = vals[~np.isnan(vals)]
                if vals.size == 0:
                    ours, v = "no seed found a path", "not reproduced"
                else:
                    ci = stats.iqm_ci(vals, reps=page.reps)
                    ours = ci_num(ci)
                    if key == "length" and opt_len is not None and opt_len > pub["length"]:
                        v = f"not comparable (our map's optimum is {opt_len} > {pub['length']:.0f})"
                    else:
                        v = value_verdict(pub[key], ci)
                counts[v.split(" (")[0]] = counts.get(v.split(" (")[0], 0) + 1
                rows.append(
                    ["", "", what, f"{pub[key]:.0f}", ours, v if v.startswith("not comparable") else f"**{v}**"]
                )
    lines = [
        "## Paper vs this suite",
        "",
        "Rule, fixed before the run: a published value is *reproduced* when it lies inside our 95% CI, "
        "*not reproduced* otherwise; an ordering the paper reports is *supported* when the lower end of the "
        "probability-of-improvement CI is above 0.5, *contradicted* when its upper end is below 0.5, "
        "*inconclusive* otherwise. Our values: IQM [95% CI] over seeds (path length and turns: over the "
        "seeds that found a path).",
        "",
    ]
    lines += table(["map", "algorithm", "metric", "paper", "this suite", "verdict"], rows)
    lines.append("")
    off = off_protocol(page)
    if off:
        lines += [
            f"Note: this experiment does not run the paper protocol ({off}); the comparison is shown for "
            "completeness, the `paper` preset is the one to judge by.",
            "",
        ]
    order_rows = []
    for m in maps:
        ranked = sorted(
            (a for a in present if page.row(m, PAPER_ROWS[a])), key=lambda a: -PAPER[paper_map(m)][a]["success"]
        )
        for i in range(len(ranked)):
            for j in range(i + 1, len(ranked)):
                a, b = ranked[i], ranked[j]
                x = page.row(m, PAPER_ROWS[a]).values("final_success")
                y = page.row(m, PAPER_ROWS[b]).values("final_success")
                poi = stats.probability_of_improvement(x, y, reps=page.reps)
                v = ordering_verdict(poi)
                counts[v] = counts.get(v, 0) + 1
                order_rows.append(
                    [
                        map_title(m),
                        f"{PAPER_NAMES[a]} > {PAPER_NAMES[b]} "
                        f"({PAPER[paper_map(m)][a]['success']:.1f} vs {PAPER[paper_map(m)][b]['success']:.1f})",
                        ci_prob(poi),
                        f"**{v}**",
                    ]
                )
    lines += ["Orderings of final success the paper reports (every pair, per map):", ""]
    lines += table(["map", "paper's claim", "P(first > second) [95% CI]", "verdict"], order_rows)
    lines += ["", meaning(counts, page), ""]
    return lines, counts


def off_protocol(page: Page) -> str:
    """The protocol keys where this experiment's runs differ from the paper's, as text."""
    diffs = []
    for k, v in PAPER_PROTOCOL.items():
        vals = sorted({str(r["config"].get(k)) for r in page.runs})
        if vals != [str(v)]:
            diffs.append(f"`{k}` = {', '.join(vals)} instead of {v}")
    return "; ".join(diffs)


def meaning(counts: dict[str, int], page: Page) -> str:
    """What the verdict counts say, in a paragraph."""
    seeds = sorted({len(r.runs) for rows in page.rows.values() for r in rows})
    n_seed = f"{seeds[0]}" if len(seeds) == 1 else f"{seeds[0]}-{seeds[-1]}"
    rep, nrep = counts.get("reproduced", 0), counts.get("not reproduced", 0)
    sup, con, inc = counts.get("supported", 0), counts.get("contradicted", 0), counts.get("inconclusive", 0)
    parts = [
        f"**What this means.** Of the {rep + nrep} published values we can compare, {rep} lie inside our 95% "
        f"intervals and {nrep} do not; of the paper's {sup + con + inc} orderings, {sup} are supported, "
        f"{con} contradicted and {inc} inconclusive at {n_seed} seeds per cell.",
    ]
    if inc > sup + con:
        parts.append(
            "Most of the paper's gaps (a few points of success rate) are smaller than the spread between "
            "seeds, so at this seed count they can neither be confirmed nor ruled out; a single run per "
            "algorithm, as the paper appears to report, cannot separate them either."
        )
    elif sup > con:
        parts.append("Where an ordering is supported, the improvement holds across seeds, not only in one run.")
    if con:
        parts.append("A contradicted ordering means the other algorithm is better in most seed pairs here.")
    parts.append(
        "Caveats: the maps are reconstructed from the paper's text (its figures are unavailable), the "
        "paper gives no seed count, intervals or epoch length, and it does not say whether a path's "
        "length counts moves or cells (ours counts moves), so absolute values can differ for reasons "
        "other than the algorithms."
    )
    return " ".join(parts)
