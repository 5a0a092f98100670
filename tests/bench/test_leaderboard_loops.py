"""The loops section: collapse counts, greedy loops and the value bound from hand-made runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from perdpp.bench.leaderboard.model import FigureDir, build_page
from perdpp.bench.leaderboard.sections import loops


def _run(agent: str, seed: int, rates: list[float], cycle: bool, qmax: float) -> dict[str, Any]:
    curve = [
        {
            "epoch": i + 1,
            "success_rate": r,
            "mean_return": 100.0 * (i + 1),
            "episodes": 10,
            "greedy_cycle": cycle,
            "q_max_abs": qmax,
        }
        for i, r in enumerate(rates)
    ]
    cfg = {
        "agent.name": agent,
        "agent.gamma": 0.9,
        "agent.reward_scale": 0.01,
        "agent.eps_end": 0.05,
        "env.map": "map3",
    }
    final = sum(rates[-2:]) / 2
    return {
        "label": f"{agent}+uniform",
        "variant": "",
        "map": "map3",
        "seed": seed,
        "config": cfg,
        "result": {"curve": curve, "final_success": final},
    }


def test_collapse_loops_and_bound(tmp_path: Path) -> None:
    runs = [
        _run("dqn", 0, [0.0, 0.5, 0.8, 0.9], False, 5.0),
        _run("dqn", 1, [0.0, 0.4, 0.7, 0.8], False, 5.0),
        _run("nstep", 0, [0.0, 0.3, 0.0, 0.0], True, 40.0),
        _run("nstep", 1, [0.0, 0.05, 0.0, 0.0], True, 40.0),
    ]
    page = build_page("cause", {}, runs, 100)
    lines = loops.section(page, FigureDir(tmp_path, tmp_path.name))
    text = "\n".join(lines)
    assert "## Loops and value growth" in text
    nstep = next(line for line in lines if "nstep+uniform" in line)
    dqn = next(line for line in lines if "dqn+uniform" in line)
    assert "| 1/2 |" in nstep and "100%" in nstep  # seed 0 peaked at 0.3 and fell to 0; seed 1 never reached 0.10
    assert "| 0/2 |" in dqn and "| 0% |" in dqn
    ratio = float(nstep.rstrip(" |").split("=")[-1])
    assert ratio > 1.0  # 40 stored units is more than any value the map's reward pays at gamma 0.9
    assert "n = 4" in text and ("loop" in text or "goal" in text)


def test_one_mechanism_has_no_section(tmp_path: Path) -> None:
    page = build_page("one", {}, [_run("dqn", 0, [0.1, 0.2], False, 1.0)], 100)
    assert loops.section(page, FigureDir(tmp_path, tmp_path.name)) == []


def test_the_elastic_page_shows_the_cause_experiment(tmp_path: Path) -> None:
    from perdpp.bench.leaderboard.sections import elastic_cause

    cause = build_page(
        "elastic-cause", {}, [_run("dqn", 0, [0.1, 0.9], False, 5.0), _run("elastic", 0, [0.3, 0.0], True, 9.0)], 100
    )
    figs = FigureDir(tmp_path, tmp_path.name)
    page = build_page("elastic", {"cause_page": cause}, [_run("elastic", 1, [0.2, 0.4], False, 3.0)], 100)
    text = "\n".join(elastic_cause.section(page, figs))
    assert text.startswith("## Why Elastic DQN collapses") and "## Loops" not in text
    assert "elastic+uniform" in text and "seeds 0-0" in text
    assert elastic_cause.section(build_page("elastic", {}, page.runs, 100), figs) == []
