"""A crossing on Gymnasium tasks: scored by the last-100-episode return, compared within each task."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from perdpp.agents import config as agent_config
from perdpp.bench.leaderboard import FigureDir, build_page, replay, write_leaderboards
from perdpp.bench.leaderboard.sections import profiles, sampler_diag
from perdpp.bench.store import CellRecord, Store, cell_key

from lb_synthetic import commit_cells

REPS = 300
EPOCHS = 6
SMALL = {"env.kind": "gym", "train.epochs": EPOCHS, "train.epoch_steps": 100, "train.final_window": 2}
SAMPLERS = ("uniform", "per", "per_laber", "per_dpp")
#: Each task's scale: a return of level q (0..1) is offset + scale * q, so the tasks differ by a factor 10.
TASKS = {"CartPole-v1": (20.0, 480.0), "Acrobot-v1": (-500.0, 40.0)}
#: Synthetic quality: per_dpp above per_laber in every run, with a spread that grows with the quality.
QUALITY = {"uniform": 0.5, "per": 0.3, "per_laber": 0.4, "per_dpp": 0.7}


def _result(rng: np.random.Generator, agent: str, sampler: str, task: str, seed: int, cfg: dict) -> dict[str, Any]:
    offset, scale = TASKS[task]
    q = QUALITY[sampler] + rng.uniform(-0.02, 0.02)
    spread = QUALITY[sampler]
    curve = [
        {"epoch": e + 1, "mean_return": offset + scale * q, "batch_spread": spread, "batch_logdet": -1.0 / spread}
        for e in range(EPOCHS)
    ]
    return {
        "agent": agent,
        "sampler": sampler,
        "map": task,
        "map_digest": "d-" + task,
        "seed": seed,
        "config": cfg,
        "config_hash": agent_config.config_hash(agent_config.from_flat(cfg)),
        "final_return": offset + scale * q,
        "last100_return": offset + scale * q,
        "final_episodes": 5,
        "greedy_return": offset + scale * q,
        "best_greedy_return": offset + scale * q,
        "best_epoch": 1,
        "env_steps": EPOCHS * 100,
        "episodes": 30,
        "max_episode_steps": 500,
        "updates": 10,
        "wall_s": 60.0,
        "steps_per_s": 33.0,
        "timing": {},
        "group_seeds": [seed],
        "curve": curve,
    }


@pytest.fixture(scope="module")
def store_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("gym-crossing") / "results.db"
    rng = np.random.default_rng(3)
    cells, results = [], []
    for agent in ("dqn", "nstep"):
        for sampler in SAMPLERS:
            for task in TASKS:
                cfg = agent_config.build(agent, sampler, {**SMALL, "env.map": task})
                h = agent_config.config_hash(cfg)
                for seed in range(4):
                    label = f"{cfg.label}+{sampler}"
                    cells.append(CellRecord(cell_key(h, seed), h, seed, agent, sampler, task, cfg.flat(), label, ""))
                    results.append(_result(rng, agent, sampler, task, seed, cfg.flat()))
    spec = {
        "name": "replay-gym",
        "page": {
            "sections": ["crossing", "profiles", "sampler_diag"],
            "primary": {"x": "per_dpp", "y": "per_laber", "question": "diversity?"},
            "second": {"x": "per_laber", "y": "per"},
        },
    }
    with Store(path) as store:
        store.register_experiment(
            "replay-gym", cells, source="preset replay-gym", description="Synthetic.", protocol="tiny", spec=spec
        )
        commit_cells(store, cells, results)
    return path


def _page(store_path: Path):  # noqa: ANN202 - a Page
    with Store(store_path) as store:
        exp = next(e for e in store.experiments() if e["name"] == "replay-gym")
        return build_page("replay-gym", exp, store.runs("replay-gym"), REPS, "synthetic")


@pytest.fixture(scope="module")
def text(store_path: Path, tmp_path_factory: pytest.TempPathFactory) -> str:
    out = tmp_path_factory.mktemp("pages")
    with Store(store_path) as store:
        write_leaderboards(store, out, reps=REPS)
    return (out / "replay-gym.md").read_text(encoding="utf-8")


def test_the_score_is_the_last_100_episode_return_compared_within_each_task(text: str) -> None:
    assert "Probability of improvement in last-100-episode return, pooled over step mechanisms and tasks" in text
    assert "on the same task (ties count half), averaged over tasks" in text
    primary = next(line for line in text.splitlines() if line.startswith("| primary |"))
    assert "1.00 [1.00, 1.00]" in primary and "pooled over dqn, nstep" in primary
    second = next(line for line in text.splitlines() if line.startswith("| second |"))
    assert "1.00 [1.00, 1.00]" in second


def test_the_grid_shows_returns_per_task_and_pools_no_returns_across_tasks(text: str) -> None:
    block = text.split("### Last-100-episode return of every combination (IQM [95% CI], per task)")[1].split("###")[0]
    assert "| step mechanism | sampler | runs | CartPole-v1 | Acrobot-v1 |" in block
    assert "all tasks" not in block
    row = next(line for line in block.splitlines() if line.startswith("| dqn | per_dpp |"))
    cart, acro = row.split(" | ")[3:5]
    assert 340 < float(cart.split()[0]) < 360 and -475 < float(acro.split()[0]) < -465  # 20 + 480 q, -500 + 40 q
    assert "Final success" not in text.split("## Comparisons named before the run")[1].split("## Performance")[0]


def test_profiles_say_why_they_are_not_drawn(store_path: Path, tmp_path: Path) -> None:
    lines = profiles.section(_page(store_path), FigureDir(tmp_path, tmp_path.name))
    assert lines[0] == "## Performance profiles" and "returns are on each task's own scale" in lines[2]


def test_diagnostics_relate_to_the_score_by_its_rank_within_each_task(store_path: Path, tmp_path: Path) -> None:
    text = "\n".join(sampler_diag.section(_page(store_path), FigureDir(tmp_path, tmp_path.name)))
    assert "`batch_spread` P(per_dpp > per_laber) = 1.00 [1.00, 1.00]" in text
    # Spread tracks quality in every run: within each task, higher spread, higher rank.
    assert "goes with higher last-100-episode return (its rank within the run's task)" in text
    assert "**Does that go with the score?**" in text


def test_within_task_ranks_are_mid_ranks_over_the_tasks_run_count() -> None:
    def run(task: str, value: float | None) -> dict[str, Any]:
        return {"map": task, "config": {"env.kind": "gym"}, "result": {"last100_return": value}}

    runs = [run("a", 10.0), run("a", 30.0), run("a", 30.0), run("b", -5.0), run("b", -50.0), run("b", None)]
    assert sampler_diag.within_task_ranks(runs) == [1 / 3, 2.5 / 3, 2.5 / 3, 1.0, 0.5, None]
    assert replay.score_of(runs) is replay.GYM_SCORE
    assert replay.final(runs[0]) == 10.0 and replay.final(runs[5]) is None


def test_one_step_mechanism_with_several_samplers_is_a_crossing(store_path: Path, tmp_path: Path) -> None:
    from perdpp.bench.leaderboard.sections import crossing

    page = _page(store_path)
    page.gym = [r for r in page.gym if r["config"]["agent.name"] == "dqn"]
    text = "\n".join(crossing.section(page, FigureDir(tmp_path, tmp_path.name)))
    primary = next(line for line in text.splitlines() if line.startswith("| primary |"))
    assert "per_dpp vs per_laber (pooled over dqn)" in primary and "| 8 | 8 |" in primary


def test_the_header_names_returns_not_success_rates(text: str) -> None:
    stats = next(line for line in text.splitlines() if line.startswith("- **Statistics:**"))
    assert stats.endswith("Scores are episode returns, each on its task's own scale.")
    assert "Success rates" not in stats


def test_units_follow_the_kinds_of_runs() -> None:
    from perdpp.bench.leaderboard.sections.header import units_text

    maze, gym = {"config": {"env.kind": "single"}}, {"config": {"env.kind": "gym"}}
    assert units_text([maze]) == "Success rates in %."
    assert units_text([gym, gym]).startswith("Scores are episode returns")
    assert units_text([maze, gym]).startswith("Success rates (mazes) in %; scores on Gymnasium tasks are episode")
