"""The worker loop with injected runners: lease takeover, failures, held-out evaluation, progress."""

from __future__ import annotations

import io
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from perdpp import envs
from perdpp.bench.executors.experiment import run_experiment
from perdpp.bench.executors.runner import GroupTask
from perdpp.bench.grid import GridSpec, expand, merge_flags
from perdpp.bench.leaderboard import write_leaderboards
from perdpp.bench.progress import ProgressBar
from perdpp.bench.store import Store

CALLS: list[list[int]] = []


def fake_runner(task: GroupTask, progress: Any) -> list[dict[str, Any]]:
    """Deterministic stand-in for agents.train: a score that depends on the seed only."""
    CALLS.append(list(task.seeds))
    progress(1.0)
    digest = envs.load_map(task.config["env.map"]).digest()
    return [
        {
            "seed": s,
            "map_digest": digest,
            "final_success": s / 10,
            "convergence_epoch": s + 1,
            "curve": [{"epoch": 1, "success_rate": s / 10}],
        }
        for s in task.seeds
    ]


def broken_runner(task: GroupTask, progress: Any) -> list[dict[str, Any]]:
    raise RuntimeError("learner diverged")


def _exp(seeds: str = "0-3") -> Any:
    return expand(merge_flags(GridSpec(name="inj"), runs="dqn", maps="map1", seeds=seeds))


def test_lockstep_group_runs_once_and_commits_each_seed(tmp_path: Path) -> None:
    CALLS.clear()
    out = run_experiment(_exp(), str(tmp_path / "s.db"), runner=fake_runner)
    assert out.ok and out.committed == 4
    assert CALLS == [[0, 1, 2, 3]]  # one lockstep group, four cells
    with Store(tmp_path / "s.db") as st:
        runs = st.runs("inj")
    assert [r["group_seeds"] for r in runs] == ["0,1,2,3"] * 4
    assert [r["result"]["final_success"] for r in runs] == [0.0, 0.1, 0.2, 0.3]


def test_expired_foreign_claim_is_waited_for_then_taken_over(tmp_path: Path) -> None:
    exp = _exp("0-1")
    path = tmp_path / "s.db"
    from perdpp.bench.executors.experiment import register

    with Store(path) as st:
        register(st, exp)
        # A worker on another machine holds seed 1 and then goes silent.
        assert st.claim("elsewhere:4242:dead", [exp.cells[1].key], lease_s=1.5)
    CALLS.clear()
    t0 = time.monotonic()
    out = run_experiment(exp, str(path), runner=fake_runner)
    assert out.ok and out.committed == 2
    assert time.monotonic() - t0 >= 1.0  # it waited for the lease, not stole a live claim
    assert CALLS == [[0], [1]]


def test_runner_failure_releases_claims_and_reports(tmp_path: Path, capsys) -> None:
    path = tmp_path / "s.db"
    out = run_experiment(_exp("0-1"), str(path), runner=broken_runner)
    assert not out.ok and out.committed == 0
    assert "learner diverged" in out.failures[0]
    with Store(path) as st:
        assert set(st.cell_states(c.key for c in _exp("0-1").cells).values()) == {"pending"}
        [status] = st.status()
    assert (status.done, status.running) == (0, 0)
    out = run_experiment(_exp("0-1"), str(path), runner=fake_runner)  # fixed code resumes
    assert out.ok and out.committed == 2


def test_heldout_evaluation_is_recorded_and_reported(tmp_path: Path) -> None:
    spec = merge_flags(
        GridSpec(name="gen"),
        runs="dqn",
        maps="sparse16@0",
        seeds="0-1",
        sets=[
            "train.epochs=2",
            "train.epoch_steps=100",
            "train.final_window=1",
            "agent.learning_starts=50",
            "env.max_episode_steps=50",
        ],
    )
    spec.eval_maps = ["sparse16@10000-10001"]
    out = run_experiment(expand(spec), str(tmp_path / "g.db"))
    assert out.ok
    with Store(tmp_path / "g.db") as st:
        runs = st.runs("gen")
        write_leaderboards(st, tmp_path / "lb", reps=200)
    for r in runs:
        held = r["result"]["heldout"]
        assert [h["map"] for h in held] == ["sparse16@10000", "sparse16@10001"]
        assert 0.0 <= r["result"]["heldout_success"] <= 1.0
    page = (tmp_path / "lb" / "gen.md").read_text()
    assert "## Held-out generalisation (reported apart)" in page and "sparse16@10001" in page


def test_progress_line_counts_and_eta() -> None:
    buf = io.StringIO()
    bar = ProgressBar(10, done=2, stream=buf)
    start = bar._start
    assert bar.line(2, 2, now=start + 5) == "[#####-------------------] 2/10 done, 2 running, 6 left, ETA --"
    # 3 cells finished in this run in 30 s, 5 not done yet -> 50 s.
    assert bar.line(5, 2, now=start + 30).endswith("5/10 done, 2 running, 3 left, ETA 0m50s")
    assert bar.line(10, 0, now=start + 61).endswith("took 1m01s")
    # Nothing committed yet, but the running cells are half way: 1 cell-equivalent in 20 s, 7 to go.
    assert bar.line(2, 2, partial=1.0, now=start + 20).endswith("ETA 2m20s")
    bar.update(3, 1)
    bar.update(3, 2)  # same done count: no new line off a terminal
    bar.update(4, 1)
    assert len(buf.getvalue().splitlines()) == 2


def test_a_resumed_run_counts_the_cells_done_before_it(tmp_path: Path, capsys) -> None:
    path = str(tmp_path / "s.db")
    assert run_experiment(_exp("0-1"), path, runner=fake_runner).committed == 2
    capsys.readouterr()
    assert run_experiment(_exp("0-3"), path, runner=fake_runner, progress=True).committed == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if " done, " in line]
    assert lines and lines[-1].split("] ")[1].startswith("4/4 done, 0 running, 0 left")
    assert all(int(line.split("] ")[1].split("/")[0]) >= 2 for line in lines)  # never below the 2 done before


def test_seed_result_does_not_depend_on_its_lockstep_group(tmp_path: Path) -> None:
    """Why a cell is one seed: resuming a subset of a group must give the same numbers."""
    sets = [
        "train.epochs=2",
        "train.epoch_steps=100",
        "train.final_window=1",
        "agent.learning_starts=50",
        "env.max_episode_steps=50",
    ]
    results = {}
    for size in (0, 1):
        spec = merge_flags(GridSpec(name=f"g{size}"), runs="dqn", maps="map1", seeds="0-2", sets=sets)
        spec.group_size = size
        run_experiment(expand(spec), str(tmp_path / f"g{size}.db"))
        with Store(tmp_path / f"g{size}.db") as st:
            results[size] = {r["seed"]: r["result"] for r in st.runs(f"g{size}")}
    for seed in range(3):
        together, alone = results[0][seed], results[1][seed]
        assert together["group_seeds"] == [0, 1, 2] and alone["group_seeds"] == [seed]
        assert [e["success_rate"] for e in together["curve"]] == [e["success_rate"] for e in alone["curve"]]
        assert [e["loss"] for e in together["curve"]] == [e["loss"] for e in alone["curve"]]
        assert together["final_path"] == alone["final_path"]


def test_editing_a_map_file_reruns_its_finished_cells(tmp_path: Path, capsys) -> None:
    """A map keeps its name (and so its cell keys) when its file is edited; its old results must not be reused."""
    grid = tmp_path / "tiny.txt"
    grid.write_text("S...\n.#..\n....\n...G\n")
    exp = expand(merge_flags(GridSpec(name="edit"), runs="dqn", maps=str(grid), seeds="0-1"))
    path = str(tmp_path / "s.db")
    CALLS.clear()
    assert run_experiment(exp, path, runner=fake_runner).committed == 2
    assert run_experiment(exp, path, runner=fake_runner).committed == 0  # unchanged map: resume skips
    grid.write_text("S...\n.##.\n....\n...G\n")
    exp2 = expand(merge_flags(GridSpec(name="edit"), runs="dqn", maps=str(grid), seeds="0-1"))
    assert [c.key for c in exp2.cells] == [c.key for c in exp.cells]
    out = run_experiment(exp2, path, runner=fake_runner)
    assert out.committed == 2 and out.ok
    assert CALLS == [[0, 1], [0, 1]]
    assert "older version of their map file" in capsys.readouterr().err
    new_digest = envs.load_map(str(grid)).digest()
    with Store(path) as st:
        live = st.runs("edit")
        assert st.count_runs(live_only=False) == 4
    assert [r["map_digest"] for r in live] == [new_digest, new_digest]


def _deleting_runner(task: GroupTask, progress: Any) -> list[dict[str, Any]]:
    """Deletes the store (and its WAL) half-way through the second group, then lets the
    heartbeat (every 0.1 s at lease 0.3 s) and the progress monitor (every 1 s) run."""
    if task.seeds == [1]:
        for suffix in ("", "-wal", "-shm"):
            Path(DELETE_AT + suffix).unlink(missing_ok=True)
        time.sleep(1.3)
    return fake_runner(task, progress)


DELETE_AT = ""


def test_store_deleted_mid_run_stops_and_is_not_recreated(tmp_path: Path) -> None:
    import pytest

    from perdpp.bench.store import StoreError

    global DELETE_AT
    path = tmp_path / "s.db"
    DELETE_AT = str(path)
    CALLS.clear()
    spec = merge_flags(GridSpec(name="del"), runs="dqn", maps="map1", seeds="0-2")
    spec.group_size = 1
    exp = expand(spec)
    with pytest.raises(StoreError, match="deleted during the run"):
        run_experiment(exp, str(path), runner=_deleting_runner, lease_s=0.3, progress=True)
    assert not path.exists() and not Path(f"{path}-wal").exists()
    assert CALLS == [[0], [1]]  # nothing trained after the fault


def test_step_progress_in_a_log_prints_once_a_minute() -> None:
    import io

    buf = io.StringIO()
    bar = ProgressBar(1000, stream=buf, unit="env steps")
    for done in range(1, 1001):
        bar.update(done)
    lines = buf.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("[") and "1/1000 env steps" in lines[0]
    assert bar.line(1000, 0).endswith("1000/1000 env steps, took 0m00s")


def test_no_group_is_claimed_after_the_claim_window_and_a_rerun_resumes(tmp_path: Path) -> None:
    exp = expand(replace(merge_flags(GridSpec(name="inj"), runs="dqn", maps="map1", seeds="0-2"), group_size=1))
    path = str(tmp_path / "s.db")
    claim_until = time.time() + 2.0

    def outlasting_runner(task: GroupTask, progress: Any) -> list[dict[str, Any]]:
        """The first group runs past the window's end; the window closes while it runs."""
        time.sleep(max(0.0, claim_until - time.time()) + 0.05)
        return fake_runner(task, progress)

    CALLS.clear()
    out = run_experiment(exp, path, runner=outlasting_runner, claim_until=claim_until)
    assert not out.ok and not out.failures and out.committed == 1 and out.done_after == 1
    assert CALLS == [[0]]  # the running group finished and was committed; no other was claimed
    with Store(path) as st:
        states = st.cell_states(c.key for c in exp.cells)
    assert sorted(states.values()) == ["done", "pending", "pending"]
    out = run_experiment(exp, path, runner=fake_runner)
    assert out.ok and out.committed == 2 and CALLS == [[0], [1], [2]]
