"""The outcome of the elastic page's default-choosing rule: which configuration, why, and the per_dpp follow-ups."""

from __future__ import annotations

import json

from perdpp.bench.grid import variants
from perdpp.bench.leaderboard import elastic_rule
from perdpp.bench.leaderboard.format import table
from perdpp.bench.leaderboard.model import FigureDir, Page


def section(page: Page, figs: FigureDir) -> list[str]:
    results = elastic_rule.tests(page.runs, reps=page.reps)
    uniform = {s: by_map for (s, sampler), by_map in results.items() if sampler == elastic_rule.CHOOSING_SAMPLER}
    if not uniform:
        return []
    choice = elastic_rule.page_choice(page, results)
    maps = list(choice.maps)
    how = "chosen by the rule" if choice.by_rule else "no configuration passes: the Table 3.1 reading stays"
    lines = ["## Outcome", ""]
    lines += _completeness(page, uniform, maps)
    lines += [f"- **Default:** `{choice.setting.text()}` ({how}).", f"- **Why:** {choice.reason()}"]
    if choice.candidates:
        lines.append(
            "- **Passing on every map, in tie-break order:** " + "; ".join(f"`{s.text()}`" for s in choice.candidates)
        )
    lines += ["", "Step-length test per configuration with uniform replay (pass / fail per map; `n/a`: no run):", ""]
    body = []
    for s, by_map in uniform.items():
        marks = [("pass" if by_map[m].passed else "fail") if m in by_map else "n/a" for m in maps]
        body.append([s.rule, s.noise, s.max_d, *marks, "**yes**" if s in choice.candidates else "no"])
    lines += table(["rule", "noise", "max_d", *maps, "all maps"], body)
    lines += ["", *_follow_ups(page, choice.setting), ""]
    return lines


def _completeness(page: Page, uniform: dict, maps: list[str]) -> list[str]:
    """A warning line when the grid is not complete: the outcome may still move."""
    try:
        spec = json.loads(page.meta.get("spec_json") or "{}")
    except json.JSONDecodeError:
        return []
    from perdpp.bench.limits import parse_seeds

    try:
        want_seeds = len(parse_seeds(str(spec.get("seeds", ""))))
    except ValueError:
        return []
    want = len(variants(spec.get("sweep") or {})) * len(maps)
    full = sum(1 for by_map in uniform.values() for m in maps if m in by_map and len(by_map[m].early) >= want_seeds)
    if full >= want:
        return []
    return [
        f"- **Provisional:** {full} of {want} configuration x map cells have all {want_seeds} seeds; the "
        "outcome can change until the grid is complete (`perdpp status`).",
        "",
    ]


def _follow_ups(page: Page, chosen: elastic_rule.Setting) -> list[str]:
    """The per_dpp runs of the Table 3.1 reading and of the chosen configuration: commands, and whether they ran."""
    held = {str(r.get("experiment")) for r in page.runs}
    first, second = elastic_rule.FOLLOW_UPS
    wanted = [(first, elastic_rule.TABLE_3_1, f"perdpp bench --preset {first}")]
    if chosen != elastic_rule.TABLE_3_1:
        wanted.append((second, chosen, f"perdpp bench --preset {first} --experiment {second} {chosen.sets()}"))
    lines = [
        "per_dpp follow-ups (PER-DPP-Elastic DQN, same maps, seeds and protocol; their rows stand beside the "
        "uniform ones below):",
        "",
    ]
    for name, setting, command in wanted:
        state = "in this page" if name in held else "not run yet"
        lines.append(f"- `{setting.text()}`: `{command}` ({state})")
    lines.append("")
    lines.append(f"then `perdpp leaderboard --experiment {page.name} --out leaderboards/` remakes this page with them.")
    return lines
