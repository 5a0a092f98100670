"""Loops and value growth: do the step mechanisms learn cycles of rewarded moves instead of the goal?

Shown on a page whose rows use at least two step mechanisms (``agent.name`` dqn, nstep,
elastic) and whose curves carry the value diagnostics. Per row and map, over seeds:

- peak and final success (median over seeds of the best epoch's success rate and of the
  final convergence success), and the seeds that *collapsed*: a peak epoch success of at
  least 0.10 and a final success below half of it (the rule is fixed here, before any
  page is made);
- the last tenth of the epochs: mean return (paper units), episodes per epoch (few and
  long episodes with a high return and no success are loops) and the share of
  end-of-epoch greedy rollouts from the start that cycle (``greedy_cycle``);
- the largest online |Q| on the visited states in the last epoch against the largest
  value the reward can pay on the map (value iteration at the run's gamma under its reward, in stored
  units): a ratio above 1 is a value the reward cannot justify.

Then, per map and gamma, what the best loop is worth against the goal under the one-step
target (``envs.target_fixed_point.loop_value``), and where the fixed point of each target sends the greedy policy
from the start (``envs.target_fixed_point``): the one-step target (n = 1: the optimal
policy) and the uncorrected n-step targets under epsilon-greedy behaviour at the final
exploration rate and at 0.3 (a rate the agents pass through while epsilon decays).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from perdpp.bench.leaderboard.format import table
from perdpp.bench.leaderboard.model import FigureDir, Page, Row

MECHANISMS = ("dqn", "nstep", "elastic")
COLLAPSE_PEAK = 0.10
TARGET_N = (1, 2, 3, 4)
MID_EPSILON = 0.3


def _curve(run: dict[str, Any]) -> list[dict[str, Any]]:
    return run["result"].get("curve") or []


def _tail(curve: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return curve[-max(1, len(curve) // 10) :]


def _mean(values: list[float | None]) -> float:
    vals = [float(v) for v in values if v is not None]
    return float(np.mean(vals)) if vals else float("nan")


@lru_cache(maxsize=64)
def _value_bound(map_name: str, gamma: float, reward: str) -> float:
    """The largest optimal action value on the map at ``gamma`` under ``env.reward``, paper units (value iteration)."""
    from perdpp import envs
    from perdpp.envs.oracle import value_iteration

    rewards = envs.Rewards(shaping=envs.Rewards().closer, shaping_gamma=gamma) if reward == "potential" else None
    _, q = value_iteration(envs.load_map(map_name), gamma, rewards)
    return float(np.abs(q).max())


@lru_cache(maxsize=64)
def _loop_value(map_name: str, gamma: float) -> tuple[float, float]:
    from perdpp import envs
    from perdpp.envs.target_fixed_point import loop_value

    return loop_value(envs.load_map(map_name), gamma)


@lru_cache(maxsize=256)
def _target(map_name: str, n: int, gamma: float, epsilon: float) -> str:
    from perdpp import envs
    from perdpp.envs.target_fixed_point import greedy_outcome

    o = greedy_outcome(envs.load_map(map_name), n, gamma, epsilon)
    mark = "" if o.converged else " (not converged)"
    if o.outcome == "loop":
        return f"loop of {o.cycle_length} after {o.length - o.cycle_length}{mark}"
    return f"{o.outcome} in {o.length}{mark}"


def _row_line(row: Row) -> list[Any] | None:
    curves = [_curve(r) for r in row.runs]
    if not curves or not all(curves) or "greedy_cycle" not in curves[0][-1]:
        return None
    peaks = np.array([max(float(e["success_rate"]) for e in c) for c in curves])
    finals = row.values("final_success")
    collapsed = int(np.sum((peaks >= COLLAPSE_PEAK) & (finals < peaks / 2)))
    tails = [_tail(c) for c in curves]
    ret = np.median([_mean([e.get("mean_return") for e in t]) for t in tails])
    eps = np.median([_mean([e.get("episodes") for e in t]) for t in tails])
    cyc = np.mean([_mean([float(bool(e.get("greedy_cycle"))) for e in t]) for t in tails])
    qmax = np.median([float(c[-1]["q_max_abs"]) if c[-1].get("q_max_abs") is not None else np.nan for c in curves])
    gamma, scale = float(row.config("agent.gamma")), float(row.config("agent.reward_scale"))
    bound = _value_bound(row.map, gamma, str(row.config("env.reward") or "paper")) * scale
    return [
        row.name,
        len(row.runs),
        f"{np.median(peaks):.2f}",
        f"{np.median(finals):.3f}",
        f"{collapsed}/{len(row.runs)}",
        f"{ret:.0f}",
        f"{eps:.1f}",
        f"{100 * cyc:.0f}%",
        f"{qmax:.2f} / {bound:.2f} = {qmax / bound:.2f}",
    ]


def section(page: Page, figs: FigureDir) -> list[str]:
    mechanisms = {str(r["config"].get("agent.name")) for r in page.runs}
    if len(mechanisms & set(MECHANISMS)) < 2:
        return []
    body: list[list[Any]] = []
    for m in page.maps:
        for row in page.rows[m]:
            line = _row_line(row)
            if line is not None:
                body.append([m, *line])
    if not body:
        return []
    lines = [
        "## Loops and value growth",
        "",
        f"Per row and map, medians over seeds unless marked. *Collapsed*: a seed whose best epoch reached a "
        f"success rate of at least {COLLAPSE_PEAK:.2f} and whose final success is below half of it. The last "
        "tenth of the epochs gives the mean return (paper units), the episodes per 500-step epoch and the "
        "share of end-of-epoch greedy rollouts from the start that loop (mean over seeds and epochs). "
        "|Q| max: the online net's largest |Q| on the last epoch's visited states against the largest "
        "optimal value on the map (value iteration at the run's gamma under its reward), in stored units.",
        "",
    ]
    lines += table(
        ["map", "row", "seeds", "peak", "final", "collapsed", "return", "episodes", "greedy loops", "|Q| max / bound"],
        body,
    )
    lines.append("")
    eps_final = sorted({float(r["config"].get("agent.eps_end")) for r in page.runs})
    gammas = sorted({float(r["config"].get("agent.gamma")) for r in page.runs})
    loop_rows = []
    for m in page.maps:
        for g in gammas:
            best, no_goal = _loop_value(m, g)
            loop_rows.append([m, g, f"{best:.1f}", f"{no_goal:.1f}", f"{100 * (best - no_goal) / abs(best):.2f}%"])
    lines += [
        "What a loop is worth under the one-step target (value iteration on the known map, paper units, "
        "from the start): the optimal value, and the best value of a policy that never enters the goal "
        "(it can only collect closer rewards, through cycles). A small gap means the goal barely "
        "out-earns looping, so small errors in the learned values can make the greedy policy loop.",
        "",
    ]
    lines += table(["map", "gamma", "V*(start)", "best without the goal", "gap"], loop_rows)
    lines.append("")
    rows = []
    for m in page.maps:
        for g in gammas:
            for eps in (*eps_final, MID_EPSILON):
                rows.append([m, g, eps, *[_target(m, n, g, eps) for n in TARGET_N]])
    lines += [
        "Where each target's fixed point on the known map sends the greedy policy from the start "
        "(`envs.target_fixed_point`: no network, no sampling, no time limit). n = 1 is the one-step "
        "target (the optimal policy); n > 1 the uncorrected n-step target, whose rewards come from the "
        "epsilon-greedy behaviour.",
        "",
    ]
    lines += table(["map", "gamma", "epsilon", *[f"n = {n}" for n in TARGET_N]], rows)
    lines.append("")
    return lines
