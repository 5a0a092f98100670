"""The paper's published numbers and the verdict rules that judge ours against them.

Two sets of rules. The general comparison (``sections.vs_paper``, any page on a paper
map): a published value is *reproduced* when it lies inside our 95% CI; an ordering
is *supported*, *contradicted* or *inconclusive* by where the CI of the probability of
improvement lies against 0.5. The claims page (``sections.claims``, the ``paper``
preset) judges only what the paper states (:func:`paper_orderings`), a published
single run against the spread of our seeds (:func:`single_value_verdict`), leaves
floor cells unscored (:func:`at_floor`), reads a never-succeeding seed's convergence
as never (:func:`convergence_epoch`) and sizes every inconclusive ordering
(:func:`seeds_for_power`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from perdpp.bench import stats

#: The paper's published results (arXiv 2503.07411, Tables 3.2-3.4):
#: final success %, convergence epoch, best greedy path length and turns.
PAPER: dict[str, dict[str, dict[str, float]]] = {
    "map1": {
        "dqn": {"success": 51.9, "epoch": 63, "length": 27, "turns": 6},
        "elastic": {"success": 54.1, "epoch": 62, "length": 25, "turns": 10},
        "pded": {"success": 56.7, "epoch": 50, "length": 23, "turns": 7},
    },
    "map2": {
        "dqn": {"success": 66.2, "epoch": 47, "length": 28, "turns": 6},
        "elastic": {"success": 69.1, "epoch": 53, "length": 28, "turns": 11},
        "pded": {"success": 70.6, "epoch": 46, "length": 25, "turns": 6},
    },
    "map3": {
        "dqn": {"success": 55.0, "epoch": 78, "length": 23, "turns": 16},
        "elastic": {"success": 64.3, "epoch": 76, "length": 22, "turns": 15},
        "pded": {"success": 64.2, "epoch": 58, "length": 19, "turns": 8},
    },
}


def paper_map(name: str) -> str | None:
    """The paper's map (``map1``..``map3``) that a map of this suite reconstructs, or None.

    Both versions of the reconstruction (``mapN-v0``, ``mapN-v1``; a bare ``mapN`` is
    the current one) are compared against the paper's values for its Map N.
    """
    base = name.removesuffix("-v0").removesuffix("-v1")
    return base if base in PAPER else None


#: The paper's algorithm names, and the rows of this suite that are those algorithms.
PAPER_NAMES = {"dqn": "DQN", "elastic": "Elastic DQN", "pded": "PER-DPP-Elastic DQN"}
PAPER_ROWS = {"dqn": "dqn+uniform", "elastic": "elastic+uniform", "pded": "pded"}

#: The paper protocol as the ``paper`` preset runs it.
PAPER_PROTOCOL = {"train.epochs": 100, "train.epoch_steps": 500, "env.max_episode_steps": 100, "train.final_window": 10}


def value_verdict(paper_value: float, ci: stats.Interval) -> str:
    """*reproduced* when the paper's number lies inside our 95% CI, else *not reproduced*."""
    return "reproduced" if ci.contains(paper_value) else "not reproduced"


def ordering_verdict(poi: stats.Interval) -> str:
    """For a claim "A better than B" and P(A > B) with its CI.

    *supported* when the CI's lower end is above 0.5, *contradicted* when its
    upper end is below 0.5, *inconclusive* otherwise.
    """
    if poi.low > 0.5:
        return "supported"
    if poi.high < 0.5:
        return "contradicted"
    return "inconclusive"


# -- the claims page's rules --------------------------------------------------------
#
# The page of the ``paper`` preset tests only what the paper states, by the rules below,
# fixed before its run. The paper reports one run per algorithm and map: a published value
# is a draw, not a mean, so it is judged against the spread of our seeds, not against the
# interval of our IQM.

#: A published value is *consistent* when it lies within this central share of our per-seed values.
CENTRAL = 0.90
#: A cell is at the floor (not informative) when at least this share of its seeds end with final success 0.
FLOOR_SHARE = 0.8
#: A final-success ordering is a claim of the paper only where its gap is at least this many points.
MIN_SUCCESS_GAP = 1.0
#: Epochs over which "early" success is averaged: the early-rise claims of section 3.4.
EARLY_RISE_EPOCHS = 20
NO_EARLY_RISE_EPOCHS = 30
#: The power estimate for an inconclusive ordering: seeds per cell tried, resamples per try, the
#: bootstrap replicates of each resample's CI, and the power asked for.
POWER = 0.8
POWER_SEEDS: tuple[int, ...] = (10, 20, 40, 80, 160)
POWER_RESAMPLES = 500
POWER_REPS = 400


def central_range(values: np.ndarray, share: float = CENTRAL) -> tuple[float, float]:
    """The central ``share`` of ``values`` (NaN left out): its lower and upper percentiles (linear)."""
    v = np.asarray(values, dtype=float)
    v = v[~np.isnan(v)]
    tail = (1.0 - share) / 2.0 * 100.0
    low, high = np.percentile(v, [tail, 100.0 - tail])
    return float(low), float(high)


def single_value_verdict(paper_value: float, values: np.ndarray) -> str:
    """*consistent* when the paper's one run lies within the central 90% of our per-seed values."""
    low, high = central_range(values)
    return "consistent" if low - 1e-9 <= paper_value <= high + 1e-9 else "inconsistent"


def at_floor(final_success: np.ndarray) -> bool:
    """True when at least :data:`FLOOR_SHARE` of the seeds end with final success 0."""
    v = np.asarray(final_success, dtype=float)
    return bool(v.size and np.mean(v == 0.0) >= FLOOR_SHARE - 1e-12)


def never_succeeds(curve: list[dict[str, Any]]) -> bool:
    """True when no epoch of the curve has a positive success rate."""
    return bool(curve) and all(not (e.get("success_rate") or 0.0) > 0.0 for e in curve)


def convergence_epoch(result: dict[str, Any]) -> float:
    """A run's convergence epoch; ``inf`` ("never") when it never reaches a positive success rate.

    The stored epoch of such a run is 1 (its final success 0 is reached at once); read as an
    epoch it would rank first, so the page reads it from the curve as never instead.
    """
    if never_succeeds(result.get("curve") or []):
        return math.inf
    epoch = result.get("convergence_epoch")
    return math.nan if epoch is None else float(epoch)


def ranked_poi(x: np.ndarray, y: np.ndarray, *, reps: int = stats.DEFAULT_REPS, seed: int = 0) -> stats.Interval:
    """P(X > Y) with its CI, as :func:`stats.probability_of_improvement`, for values that may be infinite.

    The values are replaced by their joint ranks first (ties keep one rank), which keeps every
    comparison and makes ``inf`` (never, no path) a rank like any other.
    """
    _, ranks = np.unique(np.concatenate([x, y]), return_inverse=True)
    return stats.probability_of_improvement(ranks[: len(x)], ranks[len(x) :], reps=reps, seed=seed)


def shifted(x: np.ndarray, y: np.ndarray, gap: float) -> np.ndarray:
    """``x`` moved so that its median (of its finite values) lies ``gap`` above ``y``'s: an effect of that size.

    Infinite values stay where they are (a seed that never converged stays never).
    """
    fx, fy = x[np.isfinite(x)], y[np.isfinite(y)]
    if fx.size == 0 or fy.size == 0:
        return x + gap
    return x + (float(np.median(fy)) + gap - float(np.median(fx)))


def power(
    x: np.ndarray,
    y: np.ndarray,
    n: int,
    *,
    resamples: int | None = None,
    reps: int | None = None,
    confidence: float = stats.DEFAULT_CONFIDENCE,
    seed: int = 0,
) -> float:
    """The share of ``resamples`` experiments of ``n`` seeds per side whose P(X > Y) CI lies above 0.5.

    Each experiment draws ``n`` seeds with replacement from ``x`` and from ``y``, and its CI is the
    percentile bootstrap of :func:`stats.probability_of_improvement` (``reps`` replicates). Both draws
    are made as counts of each of our per-seed values (a multinomial), which is the same resampling:
    P(X > Y) of a sample is ``cx K cy / n^2`` with ``K[a, b] = [x_a > y_b] + 0.5 [x_a = y_b]``, so the
    cost does not grow with ``n``. The counts do not depend on the values, so with one ``seed`` the
    estimate is monotone in a shift of ``x``. ``resamples`` and ``reps`` default to
    :data:`POWER_RESAMPLES` and :data:`POWER_REPS`.
    """
    resamples = POWER_RESAMPLES if resamples is None else int(resamples)
    reps = POWER_REPS if reps is None else int(reps)
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    with np.errstate(invalid="ignore"):
        comp = (x[:, None] > y[None, :]) + 0.5 * (x[:, None] == y[None, :])
    rng = np.random.default_rng(seed)
    ox = rng.multinomial(n, np.full(x.size, 1.0 / x.size), size=resamples)
    oy = rng.multinomial(n, np.full(y.size, 1.0 / y.size), size=resamples)
    tail = (1.0 - confidence) / 2.0 * 100.0
    hits = 0
    for start in range(0, resamples, 50):
        px, py = ox[start : start + 50] / n, oy[start : start + 50] / n
        bx = rng.multinomial(n, px, size=(reps, len(px)))
        by = rng.multinomial(n, py, size=(reps, len(py)))
        poi = np.einsum("brm,brm->br", bx @ comp, by) / float(n * n)
        hits += int(np.sum(np.percentile(poi, tail, axis=0) > 0.5))
    return hits / resamples


def seeds_for_power(
    x: np.ndarray, y: np.ndarray, gap: float, *, target: float = POWER, sizes: tuple[int, ...] | None = None, **kw: Any
) -> int | None:
    """The fewest seeds per cell (of ``sizes``) at which an effect of ``gap`` is resolved with ``target`` power.

    "X better than Y" by ``gap`` (in the measure's units, higher is better): our per-seed values
    with ``x`` shifted so its median lies ``gap`` above ``y``'s (:func:`shifted`), resampled at
    each size (default :data:`POWER_SEEDS`) by :func:`power`. None when no size reaches ``target``.
    """
    moved = shifted(np.asarray(x, dtype=float), np.asarray(y, dtype=float), gap)
    for n in POWER_SEEDS if sizes is None else sizes:
        if power(moved, y, n, **kw) >= target:
            return n
    return None


# -- what the paper states ------------------------------------------------------------


@dataclass(frozen=True)
class Measure:
    """A per-seed measure a claim is judged by: its wording on the page, its unit and whether higher is better."""

    name: str
    text: str
    unit: str
    higher_better: bool


MEASURES: dict[str, Measure] = {
    m.name: m
    for m in (
        Measure("final_success", "final success (mean of the last 10 epochs)", "points", True),
        Measure("convergence_epoch", "convergence epoch (never: no positive success)", "epochs", False),
        Measure("best_path_length", "best greedy path length (no path: last)", "moves", False),
        Measure("best_turns", "best greedy path turns (seeds with a path)", "turns", False),
        Measure("early_success", f"mean success over epochs 1-{EARLY_RISE_EPOCHS}", "points", True),
        Measure("first_success", f"mean success over epochs 1-{NO_EARLY_RISE_EPOCHS}", "points", True),
        Measure("step_early", "mean stored step d+1, first tenth of the epochs", "steps", True),
        Measure("step_late", "mean stored step d+1, last tenth of the epochs", "steps", True),
    )
}


@dataclass(frozen=True)
class Ordering:
    """A claim "first better than second" by ``measure`` (for the second cell: ``second_measure``).

    A cell is (paper map, algorithm). ``gap`` is the paper's difference in the measure's units
    (success as a rate in [0, 1]); None where the paper states the ordering without numbers.
    """

    text: str
    source: str
    measure: str
    first: tuple[str, str]
    second: tuple[str, str]
    gap: float | None = None
    second_measure: str | None = None


def _name(alg: str) -> str:
    return {"dqn": "DQN", "elastic": "Elastic DQN", "pded": "PDED"}[alg]


def paper_orderings() -> list[Ordering]:
    """Every ordering the paper states about its three maps (section 3.4, Tables 3.3 and 3.4)."""
    out: list[Ordering] = []
    algs = ("dqn", "elastic", "pded")
    for m in PAPER:
        n = m[-1]
        ranked = sorted(algs, key=lambda a: -PAPER[m][a]["success"])
        for i, a in enumerate(ranked):
            for b in ranked[i + 1 :]:
                pa, pb = PAPER[m][a]["success"], PAPER[m][b]["success"]
                if pa - pb >= MIN_SUCCESS_GAP - 1e-9:
                    out.append(
                        Ordering(
                            f"Map {n}: {_name(a)} > {_name(b)} final success ({pa:.1f} vs {pb:.1f})",
                            "section 3.4",
                            "final_success",
                            (m, a),
                            (m, b),
                            round((pa - pb) / 100.0, 6),
                        )
                    )
    for m in PAPER:
        n = m[-1]
        for b in ("dqn", "elastic"):
            pa, pb = PAPER[m]["pded"]["epoch"], PAPER[m][b]["epoch"]
            out.append(
                Ordering(
                    f"Map {n}: PDED converges before {_name(b)} (epoch {pa:.0f} vs {pb:.0f})",
                    "section 3.4",
                    "convergence_epoch",
                    (m, "pded"),
                    (m, b),
                    pb - pa,
                )
            )
    for m in PAPER:
        n = m[-1]
        table = "Table 3.4" if m == "map3" else "Table 3.3"
        for b in ("dqn", "elastic"):
            pa, pb = PAPER[m]["pded"]["length"], PAPER[m][b]["length"]
            out.append(
                Ordering(
                    f"Map {n}: PDED's path shorter than {_name(b)}'s ({pa:.0f} vs {pb:.0f} moves)",
                    table,
                    "best_path_length",
                    (m, "pded"),
                    (m, b),
                    pb - pa,
                )
            )
    turns = [
        ("map3", "pded", "dqn"),
        ("map3", "pded", "elastic"),
        ("map1", "dqn", "elastic"),
        ("map2", "dqn", "elastic"),
        ("map1", "pded", "elastic"),
        ("map2", "pded", "elastic"),
    ]
    for m, a, b in turns:
        pa, pb = PAPER[m][a]["turns"], PAPER[m][b]["turns"]
        text = (
            f"Map {m[-1]}: {_name(b)} more turns than {_name(a)} ({pb:.0f} vs {pa:.0f})"
            if a == "dqn"
            else f"Map {m[-1]}: {_name(a)} fewer turns than {_name(b)} ({pa:.0f} vs {pb:.0f})"
        )
        out.append(Ordering(text, "Table 3.4" if m == "map3" else "Table 3.3", "best_turns", (m, a), (m, b), pb - pa))
    for m in ("map1", "map2"):
        out.append(
            Ordering(
                f"Map {m[-1]}: Elastic DQN rises more slowly than DQN early",
                "section 3.4",
                "early_success",
                (m, "dqn"),
                (m, "elastic"),
            )
        )
    for m in ("map1", "map2"):
        out.append(
            Ordering(
                f"DQN shows no early rise on Map 3 (below Map {m[-1]})",
                "section 3.4",
                "first_success",
                (m, "dqn"),
                ("map3", "dqn"),
            )
        )
    for m in PAPER:
        for a in ("elastic", "pded"):
            out.append(
                Ordering(
                    f"Map {m[-1]}: {_name(a)}'s elastic step is large early and decreases",
                    "section 3.4",
                    "step_early",
                    (m, a),
                    (m, a),
                    second_measure="step_late",
                )
            )
    return out
