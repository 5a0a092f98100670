"""Every sampler with every step mechanism: the comparisons named before the run, then the grid.

On a page whose runs cross step mechanisms with samplers: the comparisons its experiment
names before the run (``[page]``: a primary one between two samplers, pooled over step
mechanisms and maps or families, and a second one between two combinations), then every
combination's IQM per map or family and each sampler's probability of improvement over
uniform within its step mechanism (exploratory), and the grid's wall time. Generated
families are strata whose maps are resampled too (:mod:`..replay`). The score is the
run's final success on mazes and its last-100-episode return on Gymnasium tasks
(:data:`..replay.GYM_SCORE`), where each task is a stratum and no IQM pools tasks (their
returns are on different scales; probabilities of improvement, compared within a task,
do pool).
"""

from __future__ import annotations

import datetime as _dt
from typing import Any

from perdpp.bench.leaderboard import replay
from perdpp.bench.leaderboard.format import ci_num, ci_pct, ci_prob, table
from perdpp.bench.leaderboard.model import FigureDir, Page
from perdpp.bench.leaderboard.paper import ordering_verdict


def section(page: Page, figs: FigureDir) -> list[str]:
    """Nothing unless the page compares two or more samplers (under one step mechanism or several)."""
    runs = replay.crossing_runs(page.runs, page.gym)
    if not replay.is_crossing(runs):
        return []
    score = replay.score_of(runs)
    by_cell = replay.cells(runs)
    maps = page.maps if page.runs else list(dict.fromkeys(str(r["map"]) for r in runs))
    strata = replay.strata(maps)
    generated = any("@" in m for m in maps)
    unit, units = ("family", "families") if generated else ("map", "maps") if score.rate else ("task", "tasks")
    spread = (
        "the bootstrap is stratified by family and resamples maps within each family, then seeds within each drawn map"
        if generated
        else f"the bootstrap is stratified by {unit} and resamples seeds"
    )
    named = []
    primary, second = page.declared.primary, page.declared.second
    if primary is not None:
        head = f"{primary.x} against {primary.y}" + (f": {primary.question}" if primary.question else ".")
        named.append(
            f"**Primary:** {head} Probability of improvement in {score.name}, pooled over step mechanisms and "
            f"{units} (a {primary.x} run is compared with {primary.y} runs of its own step "
            f"mechanism on its own {'map' if generated else unit})."
        )
    if second is not None:
        x = second.x + (f" ({second.x_label})" if second.x_label else "")
        y = second.y + (f" ({second.y_label})" if second.y_label else "")
        pooled = "" if ":" in second.x else f", pooled over step mechanisms and {units} as the primary"
        named.append(f"**Second:** {second.what + ', ' if second.what else ''}{x} against {y}{pooled}.")
    named.append("Every other comparison on this page is **exploratory**: read it as a lead, not a finding.")
    lines = [
        "## Comparisons named before the run",
        "",
        *(f"{i}. {text}" for i, text in enumerate(named, 1)),
        "",
        f"P(X > Y) is the chance that a random seed of X ends with a higher {score.name} than a random seed of "
        f"Y on the same {unit if not generated else 'map'} (ties count half), averaged over "
        f"{units if not generated else 'maps and families'}; "
        f"95% CI: {spread}. 0.5 means no "
        "difference. Reading: *supported* (X better) when the whole interval is above 0.5, *contradicted* when it "
        "is below, *inconclusive* when it contains 0.5.",
        "",
    ]
    lines += _named(page, runs)
    lines += _grid(page, by_cell, strata, units, score)
    lines += _over_uniform(page, by_cell, strata, unit, units, score)
    lines += wall_lines(runs)
    return lines


def _named(page: Page, runs: list[dict[str, Any]]) -> list[str]:
    """The primary and the paper's comparison, with their CIs."""
    rows = []
    primary, second = page.declared.primary, page.declared.second
    x, y, steps = primary_runs(runs, page)
    if x and y and primary is not None:
        ci = replay.poi(
            replay.nested(x, replay.final, by_step=True), replay.nested(y, replay.final, by_step=True), reps=page.reps
        )
        rows.append(
            [
                "primary",
                f"{primary.x} vs {primary.y} (pooled over {', '.join(steps)})",
                len(x),
                len(y),
                ci_prob(ci),
                ordering_verdict(ci),
            ]
        )
    if second is not None and ":" not in second.x:  # two samplers, pooled as the primary is
        px, py, psteps = pooled_runs(runs, second.x, second.y)
        if px and py:
            ci = replay.poi(
                replay.nested(px, replay.final, by_step=True),
                replay.nested(py, replay.final, by_step=True),
                reps=page.reps,
            )
            rows.append(
                [
                    "second",
                    f"{second.x} vs {second.y} (pooled over {', '.join(psteps)})",
                    len(px),
                    len(py),
                    ci_prob(ci),
                    ordering_verdict(ci),
                ]
            )
    elif second is not None:
        (ps, _, pa), (bs, _, ba) = second.x.partition(":"), second.y.partition(":")
        px = [r for r in runs if replay.step_of(r) == ps and replay.sampler_of(r) == pa]
        py = [r for r in runs if replay.step_of(r) == bs and replay.sampler_of(r) == ba]
        if px and py:
            ci = replay.poi(replay.nested(px, replay.final), replay.nested(py, replay.final), reps=page.reps)
            rows.append(
                [
                    "second",
                    f"{replay.combo(ps, pa)} vs {replay.combo(bs, ba)}",
                    len(px),
                    len(py),
                    ci_prob(ci),
                    ordering_verdict(ci),
                ]
            )
    if not rows:
        return []
    return [*table(["comparison", "X vs Y", "runs X", "runs Y", "P(X > Y) [95% CI]", "reading"], rows), ""]


def primary_runs(
    runs: list[dict[str, Any]], page: Page
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[str]]:
    """The page's primary comparison's runs of X and of Y, in the step mechanisms both have, and those
    mechanisms (all empty when the page names no primary comparison)."""
    if page.declared.primary is None:
        return [], [], []
    return pooled_runs(runs, page.declared.primary.x, page.declared.primary.y)


def pooled_runs(
    runs: list[dict[str, Any]], x_name: str, y_name: str
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[str]]:
    """The runs of samplers ``x_name`` and ``y_name`` in the step mechanisms both ran with, and those mechanisms."""
    steps = replay.ordered(
        {replay.step_of(r) for r in runs if replay.sampler_of(r) == x_name}
        & {replay.step_of(r) for r in runs if replay.sampler_of(r) == y_name},
        replay.STEPS,
    )
    x = [r for r in runs if replay.sampler_of(r) == x_name and replay.step_of(r) in steps]
    y = [r for r in runs if replay.sampler_of(r) == y_name and replay.step_of(r) in steps]
    return x, y, steps


def _grid(
    page: Page,
    by_cell: dict[tuple[str, str], list[dict[str, Any]]],
    strata: list[str],
    units: str,
    score: replay.Score,
) -> list[str]:
    """IQM score of every combination, per stratum and (for a rate) over all of them: returns of different
    tasks are on different scales, so they are not pooled."""
    show = ci_pct if score.rate else ci_num
    head = ["step mechanism", "sampler", "runs", *strata, *([f"all {units}"] if score.rate else [])]
    rows = []
    for (step, sampler), rs in by_cell.items():
        sc = replay.nested(rs, replay.final)
        cols = [show(replay.iqm_ci(sc.only([s]), reps=page.reps)) if s in sc.data else "n/a" for s in strata]
        pooled = [show(replay.iqm_ci(sc, reps=page.reps))] if score.rate else []
        rows.append([step, sampler, len(rs), *cols, *pooled])
    title = (
        "### Final success of every combination (IQM % [95% CI])"
        if score.rate
        else f"### {score.name[0].upper()}{score.name[1:]} of every combination (IQM [95% CI], per task)"
    )
    return [title, "", *table(head, rows), ""]


def _over_uniform(
    page: Page,
    by_cell: dict[tuple[str, str], list[dict[str, Any]]],
    strata: list[str],
    unit: str,
    units: str,
    score: replay.Score,
) -> list[str]:
    """Each sampler's probability of improvement over uniform within its step mechanism (exploratory)."""
    rows = []
    for (step, sampler), rs in by_cell.items():
        base = by_cell.get((step, "uniform"))
        if sampler == "uniform" or not base:
            continue
        x, y = replay.nested(rs, replay.final), replay.nested(base, replay.final)
        cols = [ci_prob(replay.poi(x.only([s]), y.only([s]), reps=page.reps)) for s in strata]
        agg = replay.poi(x, y, reps=page.reps)
        rows.append([step, f"{sampler} vs uniform", *cols, ci_prob(agg), ordering_verdict(agg)])
    if not rows:
        return []
    return [
        "### Each sampler against uniform, within its step mechanism (exploratory)",
        "",
        f"P(sampler > uniform) in {score.name} [95% CI], per {unit} and over all {units}.",
        "",
        *table(["step mechanism", "comparison", *strata, f"all {units}", "reading (all)"], rows),
        "",
    ]


#: A pause longer than this between one group's finish and the next group's start splits the grid into
#: pieces (a grid run across sessions or machines, imported and resumed).
PIECE_GAP_S = 600.0


def wall_lines(runs: list[dict[str, Any]]) -> list[str]:
    """The grid's wall time from what the store records: each lockstep group's ``wall_s`` (counted once),
    and the wall time of the pieces it ran in (groups overlapping or following within ``PIECE_GAP_S``)."""
    groups: dict[tuple[str, str], tuple[float, float]] = {}
    for r in runs:
        wall = float(r["result"].get("wall_s") or 0.0)
        groups[(r["config_hash"], str(r["group_seeds"]))] = (wall, float(r["finished_at"]))
    if not groups:
        return []
    total = sum(w for w, _ in groups.values())
    pieces: list[list[float]] = []
    for start, end in sorted((f - w, f) for w, f in groups.values()):
        if pieces and start <= pieces[-1][1] + PIECE_GAP_S:
            pieces[-1][1] = max(pieces[-1][1], end)
        else:
            pieces.append([start, end])
    spans = "; ".join(f"{_day(a)} to {_day(b)} ({_hours(b - a)})" for a, b in pieces)
    return [
        "### Wall time of the grid",
        "",
        f"{len(groups)} lockstep groups, {len(runs)} runs: {_hours(total)} of group wall time summed over "
        f"groups (groups run in parallel workers overlap); {_hours(sum(b - a for a, b in pieces))} of wall time "
        f"in {len(pieces)} piece{'s' if len(pieces) > 1 else ''} (a pause of more than "
        f"{PIECE_GAP_S / 60:.0f} min between groups starts a new piece): {spans}.",
        "",
    ]


def _day(t: float) -> str:
    return _dt.datetime.fromtimestamp(t, _dt.UTC).strftime("%Y-%m-%d %H:%M UTC")


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h" if seconds >= 3600 else f"{seconds / 60:.1f} min"
