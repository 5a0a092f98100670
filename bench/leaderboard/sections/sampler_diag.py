"""Sampler diagnostics: how diverse each sampler's minibatches are, how concentrated its reuse is,
and how many start cells it covers, per step mechanism; and whether PER-DPP's diversity goes with success.

Each is a per-epoch curve key of a run (``agents.loop``): ``batch_spread`` (mean pairwise distance of
the minibatch's features under one fixed reference kernel per run), ``batch_logdet`` (log-determinant of
that kernel on the minibatch), ``reuse_top1`` (share of the epoch's draws that went to the most-drawn 1%
of held transitions), ``reuse_gini`` (Gini coefficient of draw counts), ``start_cells`` (distinct grid
cells the epoch's drawn transitions start from), ``inclusion_cv`` and ``never_drawn`` (how evenly the
importance weights correct what was drawn, and the share of transitions held all epoch never drawn), and
per_dpp's ``first_pick_lowest`` and ``keep_centroid_corr`` (``agents.sampler_diagnostics`` defines each). A
run without a key (an older run, or a key another sampler does not have) shows ``–``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from perdpp.bench import figures, stats
from perdpp.bench.leaderboard import replay
from perdpp.bench.leaderboard.format import ci_prob, table
from perdpp.bench.leaderboard.model import FigureDir, Page
from perdpp.bench.leaderboard.paper import ordering_verdict
from perdpp.bench.leaderboard.sections.crossing import primary_runs

#: The diagnostic curve keys, with how the page names them and the decimals it shows.
KEYS: dict[str, tuple[str, int]] = {
    "batch_spread": ("minibatch spread", 3),
    "batch_logdet": ("minibatch log-det", 2),
    "reuse_top1": ("draws to top 1% (%)", 1),
    "reuse_gini": ("Gini of draw counts", 3),
    "start_cells": ("start cells covered", 1),
    "inclusion_cv": ("CV of IS-corrected inclusion", 2),
    "never_drawn": ("never drawn (%)", 1),
    "first_pick_lowest": ("first pick = lowest slot (%)", 1),
    "keep_centroid_corr": ("kept vs distance from centroid (r)", 2),
}
_PERCENT = {"reuse_top1", "never_drawn", "first_pick_lowest"}
#: Epoch buckets of the curve tables.
BUCKETS = 5
MISSING = "–"
#: Bootstrap replicates of a rank correlation's interval and of a figure's bands (read by eye).
RHO_REPS = 1000
BAND_REPS = 500


def _num(v: float | None, key: str) -> str:
    if v is None or v != v:
        return MISSING
    digits = KEYS[key][1]
    return f"{100 * v:.{digits}f}" if key in _PERCENT else f"{v:.{digits}f}"


def _mean(vals: list[float | None]) -> float | None:
    got = [v for v in vals if v is not None and v == v]
    return float(np.mean(got)) if got else None


def buckets(epochs: int, n: int = BUCKETS) -> list[slice]:
    """``n`` consecutive epoch ranges covering ``epochs`` (fewer when there are fewer epochs)."""
    n = max(1, min(n, epochs))
    edges = np.linspace(0, epochs, n + 1).round().astype(int)
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def section(page: Page, figs: FigureDir) -> list[str]:
    """Nothing unless the page compares two or more samplers."""
    runs = replay.crossing_runs(page.runs, page.gym)
    if not replay.is_crossing(runs):
        return []
    by_cell = replay.cells(runs)
    lines = [
        "## Sampler diagnostics",
        "",
        "Why a sampler helps, not only whether: per run, each diagnostic's mean over its epochs, then the mean "
        "over the runs of a combination (all maps or families). Spread and log-det use one reference kernel for "
        "every sampler (per_dpp's features, standardised and with one bandwidth fixed per run), so they compare "
        f"across samplers. {MISSING}: the runs do not record it.",
        "",
    ]
    rows = []
    for (step, sampler), rs in by_cell.items():
        rows.append([step, sampler, len(rs), *(_num(_mean([replay.curve_mean(r, k) for r in rs]), k) for k in KEYS)])
    lines += [*table(["step mechanism", "sampler", "runs", *(name for name, _ in KEYS.values())], rows), ""]
    lines += reading(page, runs)
    epochs = max((len(r["result"].get("curve") or []) for r in runs), default=0)
    recorded = [k for k in KEYS if any(replay.curve_mean(r, k) is not None for r in runs)]
    if epochs and recorded:
        parts = buckets(epochs)
        head = ["step mechanism", "sampler", *(f"epochs {p.start + 1}-{p.stop}" for p in parts)]
        lines += [
            "### Diagnostics over training",
            "",
            f"Each diagnostic's mean over the runs of a combination in {len(parts)} consecutive epoch ranges "
            "(the figure under each table: per epoch, samplers pooled over step mechanisms).",
            "",
        ]
        for key in recorded:
            name = KEYS[key][0]
            body = [
                [step, sampler, *(_num(_mean([replay.curve_mean(r, key, p) for r in rs]), key) for p in parts)]
                for (step, sampler), rs in by_cell.items()
            ]
            lines += [f"**{name}** (`{key}`)", "", *table(head, body), ""]
            lines += curve_figure(page, runs, figs, key)
    return lines


def curve_figure(page: Page, runs: list[dict[str, Any]], figs: FigureDir, key: str) -> list[str]:
    """One diagnostic per epoch, one line per sampler (step mechanisms pooled): IQM over runs with its band.

    No figure when no run records ``key``.
    """
    series: dict[str, figures.Band] = {}
    for sampler in replay.ordered({replay.sampler_of(r) for r in runs}, replay.SAMPLERS):
        curves = [r["result"].get("curve") or [] for r in runs if replay.sampler_of(r) == sampler]
        xs, pts, los, his = [], [], [], []
        for e in range(max((len(c) for c in curves), default=0)):
            vals = [float(c[e][key]) for c in curves if e < len(c) and c[e].get(key) is not None]
            if not vals:
                continue
            ci = stats.iqm_ci(np.array(vals), reps=min(page.reps, BAND_REPS), seed=e)
            xs.append(float(e + 1))
            pts.append(ci.point)
            los.append(ci.low)
            his.append(ci.high)
        if xs:
            series[sampler] = figures.Band(xs, pts, los, his)
    if not series:
        return []
    file = figs.file(f"diag_{key}.png")
    name = KEYS[key][0]
    figures.curves_png(
        file,
        series,
        title=f"{name} per epoch, {page.name} (step mechanisms pooled)",
        ylabel=key,
        ylim=None,
        note="IQM over runs with its 95% bootstrap band",
    )
    return figs.link(f"{name} per epoch", file)


def within_task_ranks(runs: list[dict[str, Any]]) -> list[float | None]:
    """Each run's score as its mid-rank among the runs of its own task, over that task's run count
    (in (0, 1]): returns of different tasks on one scale of their order. None for a run without a score."""
    values = [replay.final(r) for r in runs]
    out: list[float | None] = [None] * len(runs)
    for task in {r["map"] for r in runs}:
        idx = [i for i, r in enumerate(runs) if r["map"] == task and values[i] is not None]
        v = np.array([values[i] for i in idx], dtype=float)
        for i, x in zip(idx, v):
            out[i] = float(((v < x).sum() + 0.5 * (v == x).sum() + 0.5) / len(v))
    return out


def reading(page: Page, runs: list[dict[str, Any]]) -> list[str]:
    """The sentence the data gives: does per_dpp sample more diversely than per, and does that go with
    the score (on Gymnasium tasks its rank within the run's task, since returns differ in scale)."""
    x, y, _ = primary_runs(runs, page)
    if not x or not y:
        return []
    x_name, y_name = page.declared.primary.x, page.declared.primary.y
    words = []
    for key in ("batch_spread", "batch_logdet"):
        sx = replay.nested(x, lambda r, k=key: replay.curve_mean(r, k), by_step=True)
        sy = replay.nested(y, lambda r, k=key: replay.curve_mean(r, k), by_step=True)
        if not sx.n or not sy.n:
            words.append(f"`{key}`: not recorded by these runs")
            continue
        ci = replay.poi(sx, sy, reps=page.reps)
        words.append(f"`{key}` P({x_name} > {y_name}) = {ci_prob(ci)}, {ordering_verdict(ci)}")
    text = (
        f"**Does {x_name} sample more diversely than {y_name}?** Per-run mean diagnostics, compared within "
        f"each step mechanism and map: {'; '.join(words)}."
    )
    both = x + y
    score = replay.score_of(both)
    spread = [replay.curve_mean(r, "batch_spread") for r in both]
    outcome = [replay.final(r) for r in both] if score.rate else within_task_ranks(both)
    what = score.name if score.rate else f"{score.name} (its rank within the run's task)"
    goal = "success" if score.rate else "the score"
    pairs = [(s, o) for s, o in zip(spread, outcome) if s is not None and o is not None]
    if len(pairs) >= 3:
        rho, lo, hi = rho_ci(np.array(pairs))
        if rho == rho:
            sign = (
                f"goes with higher {what}"
                if lo > 0
                else f"goes with lower {what}"
                if hi < 0
                else f"shows no clear relation to {what} (the interval includes 0)"
            )
            text += (
                f" **Does that go with {goal}?** Over the {len(pairs)} {x_name} and {y_name} runs, a run's "
                f"mean `batch_spread` {sign}: Spearman's rho = {rho:.2f} [95% CI {lo:.2f}, {hi:.2f}] "
                "(bootstrap over runs; an association, not a cause)."
            )
        else:
            text += f" **Does that go with {goal}?** No spread in the values to rank."
    return [text, ""]


def rho_ci(pairs: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """Spearman's rho of (diagnostic, success) pairs with a percentile bootstrap interval over runs."""
    rho = replay.spearman(pairs[:, 0], pairs[:, 1])
    if rho != rho:
        return rho, rho, rho
    rng = np.random.default_rng(seed)
    reps = []
    for _ in range(RHO_REPS):
        idx = rng.integers(0, len(pairs), size=len(pairs))
        reps.append(replay.spearman(pairs[idx, 0], pairs[idx, 1]))
    arr = np.array([v for v in reps if v == v])
    if arr.size == 0:
        return rho, rho, rho
    lo, hi = np.percentile(arr, [2.5, 97.5])
    return rho, float(lo), float(hi)
