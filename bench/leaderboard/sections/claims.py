"""The paper's claims, each judged by a rule written on the page before the results; the paths beside the oracle.

The page of the ``paper`` preset shows this section in place of ``vs_paper``
(:data:`perdpp.bench.leaderboard.pages.PAGE_SECTIONS`). The claims and their rules are
:mod:`perdpp.bench.leaderboard.paper`'s; this module measures them on the page's seeds.
"""

from __future__ import annotations

import datetime as _dt
import functools
from pathlib import Path
from typing import Any

import numpy as np

from perdpp.bench import stats
from perdpp.bench.leaderboard import paper
from perdpp.bench.leaderboard.elastic_rule import early_late, run_epochs, step_test
from perdpp.bench.leaderboard.format import ci_num, ci_pct, ci_prob, map_title, table
from perdpp.bench.leaderboard.model import FigureDir, Page, Row
from perdpp.bench.microbench import paper as paper_speed

#: Where the page's per-run data is committed (``perdpp export --csv``, the experiment's rows).
DATA_CSV = "leaderboards/data/{name}.csv"


def section(page: Page, figs: FigureDir) -> list[str]:
    cells = paper_cells(page)
    if len(cells) < 2:
        return []
    lines = rules_lines(page) + speed_lines(figs.path.parent)
    lines += claims_lines(page, cells)
    lines += paths_lines(page, cells)
    return lines


def paper_cells(page: Page) -> dict[tuple[str, str], Row]:
    """(paper map, algorithm) -> the page's row that is that cell (the first page map of each paper map)."""
    out: dict[tuple[str, str], Row] = {}
    for m in page.maps:
        base = paper.paper_map(m)
        if base is None:
            continue
        for alg, rname in paper.PAPER_ROWS.items():
            row = page.row(m, rname)
            if row is not None and row.runs:
                out.setdefault((base, alg), row)
    return out


# -- per-seed measures ------------------------------------------------------------------


def _mean_success(run: dict[str, Any], epochs: int) -> float:
    curve = run["result"].get("curve") or []
    vals = [float(e.get("success_rate") or 0.0) for e in curve[:epochs]]
    return float(np.mean(vals)) if vals else float("nan")


def _step(run: dict[str, Any], which: int) -> float:
    return early_late(run["result"].get("curve") or [], run_epochs(run))[which]


def per_seed(row: Row, measure: str) -> np.ndarray:
    """One value per seed of ``measure`` (:data:`paper.MEASURES`); NaN where a seed has none.

    A convergence that never comes and a path never found are ``inf``: ranked after every value.
    """
    runs = row.runs
    if measure == "final_success":
        return row.values("final_success")
    if measure == "convergence_epoch":
        return np.array([paper.convergence_epoch(r["result"]) for r in runs])
    if measure == "best_path_length":
        v = row.values("best_path_length")
        return np.where(np.isnan(v), np.inf, v)
    if measure == "best_turns":
        return row.values("best_turns")
    if measure == "early_success":
        return np.array([_mean_success(r, paper.EARLY_RISE_EPOCHS) for r in runs])
    if measure == "first_success":
        return np.array([_mean_success(r, paper.NO_EARLY_RISE_EPOCHS) for r in runs])
    if measure in ("step_early", "step_late"):
        return np.array([_step(r, 0 if measure == "step_early" else 1) for r in runs])
    raise KeyError(f"unknown claim measure {measure!r} (measures: {', '.join(paper.MEASURES)})")


def _floor(cells: dict[tuple[str, str], Row], cell: tuple[str, str]) -> bool:
    return paper.at_floor(cells[cell].values("final_success"))


# -- the rules, before the results ------------------------------------------------------


def rules_lines(page: Page) -> list[str]:
    lo = int(round((1 - paper.CENTRAL) / 2 * 100))
    sizes = ", ".join(str(n) for n in paper.POWER_SEEDS)
    lines = [
        "## The paper's claims",
        "",
        f"Per-run data: [`{DATA_CSV.format(name=page.name)}`](data/{page.name}.csv) (`perdpp export --csv DIR`, "
        f"this experiment's rows). {grid_wall_text(page)}",
        "",
        "### Rules (fixed before the run)",
        "",
        "- **Only what the paper states** is scored: its 9 final success values (section 3.4); the orderings "
        f"of final success where its gap is at least {paper.MIN_SUCCESS_GAP:g} point; PDED converging first "
        "on every map; PDED's path shortest on every map, PDED fewest turns on Map 3, Elastic DQN more turns "
        "than DQN and PDED fewer than Elastic DQN on Maps 1 and 2 (Tables 3.3, 3.4); Elastic DQN rising more "
        f"slowly than DQN early on Maps 1 and 2 (mean success over epochs 1-{paper.EARLY_RISE_EPOCHS}); no "
        f"early rise of DQN on Map 3 (its mean success over epochs 1-{paper.NO_EARLY_RISE_EPOCHS} below Maps "
        "1 and 2); the elastic step large early and decreasing (per seed, the mean stored step d+1 of the "
        "first tenth of the epochs against the last tenth).",
        f"- **A published value** is one run (the paper reports no seeds): it is *consistent* when it lies "
        f"within the central {paper.CENTRAL:.0%} of our per-seed values ({lo}th to {100 - lo}th percentile), "
        "*inconsistent* otherwise; our IQM [95% CI] stands beside it.",
        '- **An ordering** "A better than B" is judged by the probability of improvement P(A better than B) '
        "over seeds with its 95% CI: *supported* when the CI lies above 0.5, *contradicted* when below, "
        "*inconclusive* otherwise. No epoch length is needed for an ordering.",
        "- **Never:** a seed with no positive success rate in any epoch has convergence epoch *never*, "
        "ranked after every finite epoch (the count of such seeds is shown). A seed that never found a path "
        "ranks last by path length and is left out of the turns.",
        f"- **Floor:** a cell where at least {paper.FLOOR_SHARE:.0%} of the seeds end with final success 0 is "
        "*floor: not informative*; no ordering involving it is scored.",
        f"- **Seeds needed:** for every inconclusive ordering with a size in the paper, the seeds per cell "
        f"that would resolve an effect of the paper's size with {paper.POWER:.0%} power. Method: A's per-seed "
        "values are shifted so that their median is better than B's by the paper's gap (never stays never); for n "
        f"in {sizes}, {paper.POWER_RESAMPLES} experiments of n seeds per side are drawn with replacement from "
        f"these values and the share whose P(A > B) CI ({paper.POWER_REPS} bootstrap replicates) lies above "
        f'0.5 is the power; the smallest n reaching {paper.POWER:.0%} is shown, or "> '
        f'{paper.POWER_SEEDS[-1]}".',
        "",
    ]
    return lines


def grid_wall_text(page: Page) -> str:
    """The grid's wall time, first start to last finish, where the runs record when they finished."""
    spans = [
        (float(r["finished_at"]) - float(r["result"].get("wall_s") or 0.0), float(r["finished_at"]))
        for r in page.runs
        if r.get("finished_at") is not None
    ]
    if not spans:
        return ""
    start, end = min(s for s, _ in spans), max(e for _, e in spans)
    day = _dt.datetime.fromtimestamp(start, _dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return (
        f"Grid wall time: {(end - start) / 60:.1f} min from the first run's start to the last run's finish "
        f"(started {day}; a resumed grid's pause counts)."
    )


def speed_lines(pages_dir: Path) -> list[str]:
    """The preset's wall time against SB3 on the same cores, from ``perdpp microbench paper`` beside the pages."""
    m = paper_speed.load(pages_dir)
    if m is None:
        return [f"Speed against Stable-Baselines3: not measured beside these pages (`{paper_speed.COMMAND}`).", ""]
    return [
        f"Speed against Stable-Baselines3 ([`microbench-paper.md`](microbench-paper.md)): "
        f"{paper_speed.speed_sentence(m)}",
        "",
    ]


# -- the claims table ---------------------------------------------------------------------


def claims_lines(page: Page, cells: dict[tuple[str, str], Row]) -> list[str]:
    rows: list[list[str]] = []
    counts: dict[str, int] = {}
    for m in paper.PAPER:
        for alg in ("dqn", "elastic", "pded"):
            if (m, alg) not in cells:
                continue
            vals = cells[(m, alg)].values("final_success")
            pub = paper.PAPER[m][alg]["success"]
            low, high = paper.central_range(100 * vals)
            verdict = paper.single_value_verdict(pub, 100 * vals)
            counts[verdict] = counts.get(verdict, 0) + 1
            note = " (floor cell)" if _floor(cells, (m, alg)) else ""
            iqm = stats.iqm_ci(vals, reps=page.reps)
            rows.append(
                [
                    f"Map {m[-1]}: {paper.PAPER_NAMES[alg]} final success",
                    "section 3.4",
                    "final success % of each seed",
                    f"{pub:.1f}",
                    f"central 90% [{low:.1f}, {high:.1f}]; IQM {ci_pct(iqm)}",
                    f"**{verdict}**{note}",
                    "",
                ]
            )
    for o in paper.paper_orderings():
        if o.first not in cells or o.second not in cells:
            continue
        row, verdict = ordering_row(page, cells, o)
        counts[verdict] = counts.get(verdict, 0) + 1
        rows.append(row)
    lines = ["### Claims", ""]
    lines += table(
        ["the paper's claim", "where", "measure", "paper", "this suite", "verdict", "seeds for 80% power"], rows
    )
    lines += ["", summary(counts, cells), ""]
    return lines


def _cell_text(vals: np.ndarray, measure: str) -> str:
    """A side's values as the table shows them: median, and the never / no-path / missing counts."""
    present = vals[~np.isnan(vals)]
    scale = 100.0 if measure.endswith("success") else 1.0
    never = "never" if measure == "convergence_epoch" else "no path"
    if present.size == 0:
        return "no value"
    med = float(np.median(present))  # inf (never, no path) ranks last, so a median can be one
    text = f"median {never if np.isinf(med) else f'{scale * med:.1f}'}"
    extra = []
    n_inf = int(np.sum(np.isinf(present)))
    if n_inf:
        extra.append(f"{never} {n_inf}/{vals.size}")
    n_nan = vals.size - present.size
    if n_nan:
        extra.append(f"{n_nan}/{vals.size} without a value")
    return text + (f" ({', '.join(extra)})" if extra else "")


def ordering_row(page: Page, cells: dict[tuple[str, str], Row], o: paper.Ordering) -> tuple[list[str], str]:
    """One ordering's table row and its verdict."""
    second = o.second_measure or o.measure
    x_all, y_all = per_seed(cells[o.first], o.measure), per_seed(cells[o.second], second)
    x, y = x_all[~np.isnan(x_all)], y_all[~np.isnan(y_all)]
    measure = paper.MEASURES[o.measure]
    what = measure.text if o.second_measure is None else f"{measure.text} vs {paper.MEASURES[second].text}"
    sides = f"{_cell_text(x_all, o.measure)} vs {_cell_text(y_all, second)}"
    paper_text = "stated" if o.gap is None else _gap_text(o)
    floors = [c for c in dict.fromkeys((o.first, o.second)) if _floor(cells, c)]
    if floors:
        where = ", ".join(f"Map {m[-1]} {paper.PAPER_NAMES[a]}" for m, a in floors)
        return [o.text, o.source, what, paper_text, sides, f"floor: not informative ({where})", ""], "floor"
    if x.size == 0 or y.size == 0:
        return [o.text, o.source, what, paper_text, sides, "no values", ""], "no values"
    sign = 1.0 if measure.higher_better else -1.0
    if o.measure == "step_early" and second == "step_late":
        # One seed's early and late windows are a pair: the elastic page's pre-registered test.
        test = step_test(x_all, y_all, reps=page.reps)
        if test.prob is None:
            return [o.text, o.source, what, paper_text, sides, "no values", ""], "no values"
        verdict = paper.ordering_verdict(test.prob)
        return [
            o.text,
            o.source,
            what,
            paper_text,
            f"P(early > late) = {ci_prob(test.prob)}; {sides}",
            f"**{verdict}**",
            "",
        ], verdict
    poi = paper.ranked_poi(sign * x, sign * y, reps=page.reps)
    verdict = paper.ordering_verdict(poi)
    need = ""
    if verdict == "inconclusive":
        if o.gap is None:
            need = "the paper gives no size"
        else:
            n = paper.seeds_for_power(sign * x, sign * y, o.gap)
            need = f"> {paper.POWER_SEEDS[-1]}" if n is None else str(n)
    return [o.text, o.source, what, paper_text, f"P = {ci_prob(poi)}; {sides}", f"**{verdict}**", need], verdict


def _gap_text(o: paper.Ordering) -> str:
    assert o.gap is not None
    unit = paper.MEASURES[o.measure].unit
    return f"gap {100 * o.gap:.1f} {unit}" if unit == "points" else f"gap {o.gap:g} {unit}"


def summary(counts: dict[str, int], cells: dict[tuple[str, str], Row]) -> str:
    n_seeds = sorted({len(r.runs) for r in cells.values()})
    seeds = str(n_seeds[0]) if len(n_seeds) == 1 else f"{n_seeds[0]}-{n_seeds[-1]}"
    floor_cells = [f"Map {m[-1]} {paper.PAPER_NAMES[a]}" for (m, a) in cells if _floor(cells, (m, a))]
    scored = sum(counts.get(v, 0) for v in ("supported", "contradicted", "inconclusive"))
    text = (
        f"**Tally** at {seeds} seeds per cell: of {counts.get('consistent', 0) + counts.get('inconsistent', 0)} "
        f"published values, {counts.get('consistent', 0)} consistent and {counts.get('inconsistent', 0)} "
        f"inconsistent; of {scored} scored orderings, {counts.get('supported', 0)} supported, "
        f"{counts.get('contradicted', 0)} contradicted, {counts.get('inconclusive', 0)} inconclusive; "
        f"{counts.get('floor', 0)} not scored (floor)."
    )
    if floor_cells:
        text += " Floor cells: " + ", ".join(floor_cells) + "."
    return text


# -- paths beside the oracle --------------------------------------------------------------


@functools.lru_cache(maxsize=64)
def oracle(map_name: str, gamma: float, epsilon: float, steps: int) -> tuple[Any, Any]:
    """The oracle's shortest path and the reward-optimal path at ``gamma`` with its success ceiling."""
    from perdpp import envs

    maze = envs.load_map(map_name)
    return envs.solve(maze), envs.reward_optimal(maze, gamma, epsilon=epsilon, steps=steps)


def final_epsilon(row: Row) -> float:
    """The exploration rate of the row's last epoch (the agent's ``eps_end`` where a curve lacks it)."""
    vals = []
    for r in row.runs:
        curve = r["result"].get("curve") or []
        eps = curve[-1].get("epsilon") if curve else None
        vals.append(float(eps) if eps is not None else float(row.config("agent.eps_end")))
    return float(np.round(np.mean(vals), 6))


def paths_lines(page: Page, cells: dict[tuple[str, str], Row]) -> list[str]:
    lines = [
        "### Best paths beside the oracle",
        "",
        "Per cell: the best greedy path over the epochs (IQM [95% CI] over the seeds that found one), "
        "beside the oracle's shortest path (fewest turns among shortest) and the reward-optimal path: the "
        "greedy path of the optimal policy of the env's reward at the run's discount (value iteration, no "
        "time limit; its undiscounted and discounted return), with its success ceiling, the exact probability "
        "that this policy reaches the goal "
        "within the episode limit under the run's final exploration rate (the most a success rate measured "
        "with exploration on can be for that policy).",
        "",
    ]
    rows = []
    for m in paper.PAPER:
        algs = [a for a in ("dqn", "elastic", "pded") if (m, a) in cells]
        if not algs:
            continue
        refs: dict[tuple[float, float, int], tuple[Any, Any]] = {}
        for a in algs:
            row = cells[(m, a)]
            gamma = float(row.config("agent.gamma"))
            eps = final_epsilon(row)
            steps = int(row.config("env.max_episode_steps"))
            refs.setdefault((gamma, eps, steps), oracle(row.map, gamma, eps, steps))
            lens = row.values("best_path_length")
            turns = row.values("best_turns")
            found = ~np.isnan(lens)
            fs = stats.iqm_ci(row.values("final_success"), reps=page.reps)
            rows.append(
                [
                    map_title(row.map),
                    paper.PAPER_NAMES[a],
                    f"{int(found.sum())}/{lens.size}",
                    ci_num(stats.iqm_ci(lens[found], reps=page.reps)) if found.any() else "n/a",
                    ci_num(stats.iqm_ci(turns[found], reps=page.reps)) if found.any() else "n/a",
                    f"{paper.PAPER[m][a]['length']:.0f} / {paper.PAPER[m][a]['turns']:.0f}",
                    f"final success {ci_pct(fs)}",
                ]
            )
        for (gamma, eps, steps), (sol, opt) in refs.items():
            rows.append(["", "oracle: shortest path", "", str(sol.length), str(sol.turns), "", ""])
            length = f"loops (a cycle of {opt.cycle_length} moves)" if opt.loops else str(opt.length)
            ret = (
                f"discounted return {opt.value:.0f}"
                if opt.loops
                else f"return {opt.reward_sum:.0f}, discounted {opt.value:.0f}"
            )
            rows.append(
                [
                    "",
                    f"oracle: reward-optimal, gamma {gamma:g} ({ret})",
                    "",
                    length,
                    "-" if opt.loops else str(opt.turns),
                    "",
                    f"ceiling {100 * opt.success_with_exploration:.1f}% (epsilon {eps:g}, {steps} moves)",
                ]
            )
    lines += table(
        ["map", "path of", "seeds with a path", "length (moves)", "turns", "paper length / turns", "success"], rows
    )
    lines.append("")
    return lines
