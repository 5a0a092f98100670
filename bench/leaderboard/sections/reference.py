"""Our runs beside published values (the page's ``[page.reference]`` table), each task judged by one rule.

The rule, stated on the page and fixed with the preset before its runs: a task is
**consistent** when the published mean lies inside the central 90% of our seeds' scores
(their 5th to 95th percentile, linear interpolation) *and* our IQM's 95%
stratified-bootstrap CI overlaps the published mean +- its stated spread; otherwise
**inconsistent**. A task with no run of the compared row, or a seed without a score, is
reported as such, never judged on fewer seeds than it ran.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from perdpp.bench import stats
from perdpp.bench.leaderboard.format import ci_num, mean_std
from perdpp.bench.leaderboard.model import FigureDir, Page
from perdpp.bench.leaderboard.page_spec import Reference

RULE = (
    "**consistent** when the published mean lies inside the central 90% of our seeds' scores (5th to 95th "
    "percentile, linear interpolation) and our IQM's 95% stratified-bootstrap CI overlaps the published mean "
    "+- its stated spread; otherwise **inconsistent**"
)

#: How each score is computed, in the page's words.
SCORES = {
    "last100_return": "the mean return of the seed's last 100 training episodes (exploration included)",
    "eval_return": "the mean return of the seed's greedy evaluation episodes after training (train.eval_episodes)",
    "final_return": "the mean over the last train.final_window epochs of each epoch's mean training-episode return",
}


@dataclass(frozen=True)
class Verdict:
    """One task's comparison: our seeds' scores and the rule's outcome."""

    task: str
    scores: np.ndarray  # per seed, in seed order; NaN where a seed has no score
    seeds: list[int]
    published: float
    spread: float
    iqm: stats.Interval | None
    central: tuple[float, float] | None
    consistent: bool | None  # None: nothing to judge


def judge(scores: np.ndarray, published: float, spread: float, reps: int) -> tuple[Any, Any, bool | None]:
    """(IQM interval, central 90% interval, verdict) of one task's per-seed scores under :data:`RULE`."""
    if scores.size == 0 or np.isnan(scores).any():
        return None, None, None
    iqm = stats.iqm_ci(scores[:, None], reps=reps)
    lo, hi = (float(v) for v in np.percentile(scores, [5.0, 95.0]))
    inside = lo <= published <= hi
    overlaps = iqm.low <= published + spread and iqm.high >= published - spread
    return iqm, (lo, hi), bool(inside and overlaps)


def verdicts(page: Page, ref: Reference) -> list[Verdict]:
    """One :class:`Verdict` per task of ``ref``, in its order."""
    out = []
    for task, (published, spread) in ref.values.items():
        runs = sorted(
            (r for r in page.gym if r["map"] == task and r["label"] == ref.run and not r["variant"]),
            key=lambda r: int(r["seed"]),
        )
        values = [r["result"].get(ref.score) for r in runs]
        scores = np.array([np.nan if v is None else float(v) for v in values])
        iqm, central, ok = judge(scores, published, spread, page.reps)
        out.append(Verdict(task, scores, [int(r["seed"]) for r in runs], published, spread, iqm, central, ok))
    return out


def verdict_word(v: Verdict) -> str:
    if v.consistent is None:
        return "not judged (no run)" if v.scores.size == 0 else "not judged (a seed has no score)"
    return "**consistent**" if v.consistent else "**inconsistent**"


def section(page: Page, figs: FigureDir) -> list[str]:
    """Nothing when the page declares no reference."""
    ref = page.declared.reference
    if ref is None:
        return []
    lines = [
        "## Against published numbers",
        "",
        f"Published values: {ref.source}; their +- is the {ref.spread}. Our row: `{ref.run}`; its score per seed is "
        f"{SCORES[ref.score]} (`{ref.score}`), as the source scores. Rule, fixed before the runs: {RULE}.",
        "",
        "| task | seeds | our IQM [95% CI] | mean +- std | our central 90% | published | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    seed_lines = ["### Every seed (against published numbers)", "", "| task | seed | score |", "|---|---|---|"]
    for v in verdicts(page, ref):
        iqm = ci_num(v.iqm) if v.iqm is not None else "n/a"
        central = f"[{v.central[0]:.1f}, {v.central[1]:.1f}]" if v.central is not None else "n/a"
        lines.append(
            f"| {v.task} | {v.scores.size} | {iqm} | {mean_std(v.scores)} | {central} | "
            f"{v.published:g} +- {v.spread:g} | {verdict_word(v)} |"
        )
        seed_lines += [
            f"| {v.task} | {s} | {'n/a' if np.isnan(x) else f'{x:.2f}'} |" for s, x in zip(v.seeds, v.scores)
        ]
    return [*lines, "", *seed_lines, ""]


#: The summary's per-seed CSV (``data/reference.csv``): one row per (experiment, task, seed).
SEED_HEADER = ("experiment", "task", "seed", "row", "score_key", "score", "published", "published_spread", "verdict")


def seed_rows(page: Page) -> list[list[str]]:
    """``page``'s rows of the summary's per-seed CSV (none without a reference)."""
    ref = page.declared.reference
    if ref is None:
        return []
    rows = []
    for v in verdicts(page, ref):
        word = verdict_word(v).strip("*")
        for s, x in zip(v.seeds, v.scores):
            score = "" if np.isnan(x) else repr(float(x))
            rows.append([page.name, v.task, str(s), ref.run, ref.score, score, repr(v.published), repr(v.spread), word])
    return rows


#: The summary page's table: one row per (experiment, task) of every page that declares a reference.
SUMMARY_HEADER = ("protocol", "task", "source", "seeds", "our IQM [95% CI]", "our central 90%", "published", "verdict")


def summary_rows(page: Page, page_file: str) -> list[list[str]]:
    """The summary page's rows of ``page`` (none without a reference), its link ``page_file``."""
    ref = page.declared.reference
    if ref is None:
        return []
    rows = []
    for v in verdicts(page, ref):
        rows.append(
            [
                f"[{page.name}]({page_file})",
                v.task,
                ref.source,
                str(v.scores.size),
                ci_num(v.iqm) if v.iqm is not None else "n/a",
                f"[{v.central[0]:.1f}, {v.central[1]:.1f}]" if v.central is not None else "n/a",
                f"{v.published:g} +- {v.spread:g}",
                verdict_word(v),
            ]
        )
    return rows


def summary_intro() -> list[str]:
    """The summary page's opening: what it shows and the rule its verdicts follow."""
    return [
        "# Our DQN against published numbers",
        "",
        "Each row is one task of an experiment that copies a published protocol (its page, linked, names every "
        "hyperparameter, the source's score and where we differ); the score per seed is computed as the source "
        f"computes it. Rule, fixed before the runs: {RULE}.",
        "",
    ]
