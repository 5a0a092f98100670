"""Each swept option's effect: P(value > first value) with the other swept options held fixed."""

from __future__ import annotations

import json
from typing import Any

from perdpp.bench import stats
from perdpp.bench.leaderboard.format import ci_prob, table
from perdpp.bench.leaderboard.model import FigureDir, Page, split_name
from perdpp.bench.leaderboard.paper import ordering_verdict


def section(page: Page, figs: FigureDir) -> list[str]:
    """Over all maps. Rows are matched by their configs' values of the swept keys, so the
    comparison does not depend on how variant names are spelled."""
    try:
        sweep = json.loads(page.meta.get("spec_json") or "{}").get("sweep") or {}
    except json.JSONDecodeError:
        return []
    if not sweep:
        return []
    # (label, swept values) -> row name, from the first map's rows (every map has the same rows).
    rows: dict[tuple[str, tuple[Any, ...]], str] = {}
    for row in page.rows[page.maps[0]] if page.maps else []:
        label, _ = split_name(row.name)
        rows[(label, tuple(row.config(k) for k in sweep))] = row.name
    keys = list(sweep)
    body = []
    for i, key in enumerate(keys):
        values = sweep[key]
        if len(values) < 2:
            continue
        for (label, vals), base in rows.items():
            if vals[i] != values[0]:
                continue
            fixed = ", ".join(f"{k}={v}" for j, (k, v) in enumerate(zip(keys, vals)) if j != i) or "-"
            y = page.matrix(base, "final_success", page.maps)
            for other in values[1:]:
                name = rows.get((label, vals[:i] + (other,) + vals[i + 1 :]))
                if name is None:
                    # A TOML value may differ in type from the parsed config value (1 vs 1.0).
                    name = next(
                        (
                            n
                            for (lb, v), n in rows.items()
                            if lb == label and v[i] == other and v[:i] == vals[:i] and v[i + 1 :] == vals[i + 1 :]
                        ),
                        None,
                    )
                x = page.matrix(name, "final_success", page.maps) if name else None
                if x is None or y is None:
                    continue
                poi = stats.probability_of_improvement(x, y, reps=page.reps)
                body.append([f"`{key}`: {other} vs {values[0]}", label, fixed, ci_prob(poi), ordering_verdict(poi)])
    if not body:
        return []
    lines = [
        "## Effect of each swept option",
        "",
        "P(the first-named value gives a higher final success than the second), over all maps, with the "
        "other swept options held fixed; read like the paper's orderings (*supported* when the whole "
        "interval is above 0.5).",
        "",
    ]
    lines += table(["option", "agent + sampler", "other options", "P(better) [95% CI]", "reading"], body)
    lines.append("")
    return lines
