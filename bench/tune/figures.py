"""The two figures of ``tuning.md``, drawn with matplotlib (Agg, no display needed).

- ``history``: each finished trial's objective by trial number (pruned trials at the
  running value they were stopped at, in grey), with the best-so-far line.
- ``parallel``: parallel coordinates, one vertical axis per searched key (log keys on a
  log axis, categorical keys by choice) and the objective last; one line per complete
  trial, coloured by its objective.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - the backend must be chosen first
import numpy as np  # noqa: E402
from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution  # noqa: E402
from optuna.trial import FrozenTrial, TrialState  # noqa: E402


def history(trials: Sequence[FrozenTrial], out: Path, title: str) -> Path:
    """Optimisation history as PNG at ``out``."""
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    done = sorted(
        (t for t in trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED) and t.value is not None),
        key=lambda t: t.number,
    )
    comp = [t for t in done if t.state == TrialState.COMPLETE]
    pruned = [t for t in done if t.state == TrialState.PRUNED]
    if pruned:
        ax.scatter(
            [t.number for t in pruned],
            [t.value for t in pruned],
            marker="x",
            color="0.6",
            s=22,
            label="pruned (running value when stopped)",
        )
    if comp:
        ax.scatter([t.number for t in comp], [t.value for t in comp], color="tab:blue", s=22, label="complete")
        xs = [t.number for t in comp]
        best = np.maximum.accumulate([t.value for t in comp])
        ax.step(xs, best, where="post", color="tab:red", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective (normalised AUC of success rate)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if done:
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def _axis_values(trials: Sequence[FrozenTrial], key: str) -> tuple[np.ndarray, list[str], list[float]]:
    """Values of ``key`` mapped to [0, 1], with tick labels and positions for that axis."""
    dist = next(t.distributions[key] for t in trials if key in t.distributions)
    if isinstance(dist, CategoricalDistribution):
        choices = list(dist.choices)
        n = max(1, len(choices) - 1)
        vals = np.array([choices.index(t.params[key]) / n if key in t.params else np.nan for t in trials])
        return vals, [str(c) for c in choices], [i / n for i in range(len(choices))]
    assert isinstance(dist, (FloatDistribution, IntDistribution))
    lo, hi = float(dist.low), float(dist.high)
    f = (lambda v: math.log10(v)) if dist.log else (lambda v: v)  # noqa: E731
    span = (f(hi) - f(lo)) or 1.0
    vals = np.array([(f(float(t.params[key])) - f(lo)) / span if key in t.params else np.nan for t in trials])
    return vals, [f"{lo:.3g}", f"{hi:.3g}"], [0.0, 1.0]


def parallel(trials: Sequence[FrozenTrial], keys: Sequence[str], out: Path, title: str) -> Path:
    """Parallel-coordinate plot of the complete trials as PNG at ``out``."""
    comp = [t for t in trials if t.state == TrialState.COMPLETE and t.value is not None]
    keys = [k for k in keys if any(k in t.distributions for t in comp)]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.8 * (len(keys) + 1)), 4.5), dpi=110)
    if comp and keys:
        values = np.array([t.value for t in comp], dtype=float)
        vlo, vhi = float(values.min()), float(values.max())
        obj = (values - vlo) / ((vhi - vlo) or 1.0)
        cols = [_axis_values(comp, k) for k in keys]
        data = np.column_stack([c[0] for c in cols] + [obj])
        cmap = plt.get_cmap("viridis")
        order = np.argsort(values)  # best drawn last, on top
        xs = np.arange(len(keys) + 1)
        for i in order:
            ax.plot(xs, data[i], color=cmap(obj[i]), alpha=0.8, lw=1.2)
        for x, (_, labels, pos) in enumerate(cols):
            for label, y in zip(labels, pos):
                ax.annotate(label, (x, y), xytext=(4, 0), textcoords="offset points", fontsize=7, va="center")
        ax.annotate(f"{vlo:.3f}", (len(keys), 0), xytext=(4, 0), textcoords="offset points", fontsize=7)
        ax.annotate(f"{vhi:.3f}", (len(keys), 1), xytext=(4, 0), textcoords="offset points", fontsize=7)
        for x in xs:
            ax.axvline(x, color="0.3", lw=0.8)
        ax.set_xticks(xs)
        ax.set_xticklabels([*keys, "objective"], rotation=15, fontsize=8)
        sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(vlo, vhi))
        fig.colorbar(sm, ax=ax, label="objective")
    else:
        ax.text(0.5, 0.5, "no complete trial yet", ha="center", va="center", transform=ax.transAxes)
    ax.set_yticks([])
    ax.set_ylim(-0.05, 1.05)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out
