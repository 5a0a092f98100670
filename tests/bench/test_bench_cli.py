"""``perdpp bench`` end to end: bad input, dry run, resume after SIGKILL, concurrency, status, export."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from perdpp.bench.store import Store

REPO = Path(__file__).resolve().parents[2]
GRID = ["--runs", "dqn:uniform", "--maps", "map1", "--seeds", "0-5", "--group-size", "1"]


@pytest.fixture
def existing_store(tmp_path: Path) -> Path:
    path = tmp_path / "existing.db"
    Store(path).close()
    return path


BAD = [
    (["--agents", "nope"], r"unknown agent 'nope' \(valid: dqn, elastic, nstep, pded"),
    (["--runs", "dqn:nope"], r"unknown sampler 'nope' \(valid: .*uniform"),
    (["--maps", "map9"], r"unknown map 'map9'.*map1, map2, map3"),
    (["--preset", "nope"], r"unknown preset 'nope' \(valid: .*paper.*quick"),
    (["--set", "sampler.candidate_multiple=0"], r"sampler\.candidate_multiple"),
    (["--set", "sampler.alpha=-0.5"], r"sampler\.alpha"),
    (["--set", "sampler.beta0=1.5"], r"sampler\.beta0"),
    (["--set", "train.epochs=0"], r"train\.epochs"),
    (["--set", "no.such.key=1"], r"unknown config key 'no\.such\.key'"),
    (["--workers", "0"], r"--workers"),
    (["--claim-for", "soon"], r"--claim-for must be a positive duration such as 5400, 90m or 1\.5h, got 'soon'"),
    (["--claim-for", "0"], r"--claim-for must be a positive duration"),
    (["--claim-for=-5m"], r"--claim-for must be a positive duration"),
]


@pytest.mark.parametrize(("extra", "match"), BAD)
def test_bad_input_exits_2_and_leaves_store_untouched(
    extra: list[str],
    match: str,
    tmp_path: Path,
    existing_store: Path,
    capsys: pytest.CaptureFixture[str],
    cli,
    digest,
) -> None:
    import re

    for store in (tmp_path / "new.db", existing_store):
        before = digest(store)
        code, out, err = cli("bench", "--store", str(store), *extra, capsys=capsys)
        assert code == 2
        assert re.search(match, err), err
        assert err.count("\n") == 1  # one line
        assert digest(store) == before


def test_invalid_toml_reports_file_and_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], cli) -> None:
    bad = tmp_path / "broken.toml"
    bad.write_text('name = "x"\nruns = ["dqn"\nmaps = 3\n')
    store = tmp_path / "s.db"
    code, _, err = cli("bench", "--config", str(bad), "--store", str(store), capsys=capsys)
    assert code == 2
    assert "broken.toml: invalid TOML" in err and "line 3" in err
    assert not store.exists()


def test_dry_run_prints_one_line_per_cell(tmp_path: Path, capsys: pytest.CaptureFixture[str], cli) -> None:
    store = tmp_path / "s.db"
    code, out, _ = cli(
        "bench",
        "--agents",
        "dqn,elastic",
        "--samplers",
        "uniform,per",
        "--maps",
        "map1,map2",
        "--seeds",
        "0-2",
        "--dry-run",
        "--store",
        str(store),
        capsys=capsys,
    )
    assert code == 0
    lines = out.strip().splitlines()
    assert len(lines) == 2 * 2 * 2 * 3
    assert sum("elastic+per" in ln and "map2" in ln for ln in lines) == 3
    assert not store.exists()


def _runs_per_cell(store: Path) -> dict[str, int]:
    con = sqlite3.connect(store)
    rows = con.execute("SELECT cell_key, COUNT(*) FROM runs WHERE superseded = 0 GROUP BY cell_key").fetchall()
    con.close()
    return dict(rows)


def _finished_at(store: Path) -> dict[str, float]:
    con = sqlite3.connect(store)
    rows = con.execute("SELECT cell_key, finished_at FROM runs WHERE superseded = 0").fetchall()
    con.close()
    return dict(rows)


def test_resume_after_sigkill_keeps_finished_and_completes_rest(
    tmp_path: Path, tiny: list[str], cli, capsys: pytest.CaptureFixture[str]
) -> None:
    grid = [*GRID, *tiny, "--quiet", "--store", str(tmp_path / "kill.db")]
    store = tmp_path / "kill.db"
    env = dict(os.environ, PERDPP_TEST_DIE_AFTER_CELLS="2")
    # A new session makes the bench and its workers one process group, which the
    # hook SIGKILLs as a whole: kill -9 of the bench, with a cell in flight in
    # the other worker.
    proc = subprocess.run(
        [sys.executable, "-m", "perdpp.bench", "bench", *grid, "--workers", "2"],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        start_new_session=True,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    kept = _finished_at(store)
    assert 2 <= len(kept) < 6
    assert all(n == 1 for n in _runs_per_cell(store).values())
    code, out, _ = cli("status", "--store", str(store), "--json", capsys=capsys)
    # The dead bench's in-flight claim does not count as running.
    assert json.loads(out)["experiments"] == [
        {"name": "adhoc", "done": len(kept), "running": 0, "failed": 0, "left": 6 - len(kept), "total": 6}
    ]

    code, _, err = cli("bench", *grid, capsys=capsys)
    assert code == 0, err
    assert f"({6 - len(kept)} run now, {len(kept)} already done)" in err, err
    counts = _runs_per_cell(store)
    assert len(counts) == 6 and all(n == 1 for n in counts.values())
    after = _finished_at(store)
    assert all(after[k] == t for k, t in kept.items())  # earlier results kept, not redone

    # Nothing left to do; --fresh reruns everything, still one live run per cell.
    code, _, err = cli("bench", *grid, capsys=capsys)
    assert "(0 run now, 6 already done)" in err
    code, _, err = cli("bench", *grid, "--fresh", capsys=capsys)
    assert code == 0 and "(6 run now, 0 already done)" in err
    assert all(n == 1 for n in _runs_per_cell(store).values())


def test_two_concurrent_bench_processes_share_one_store(tmp_path: Path, tiny: list[str]) -> None:
    store = tmp_path / "conc.db"
    grid = ["--runs", "dqn:uniform,elastic:uniform", "--maps", "map1", "--seeds", "0-3", "--group-size", "1", *tiny]
    cmd = [sys.executable, "-m", "perdpp.bench", "bench", *grid, "--quiet", "--store", str(store)]
    procs = [
        subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    counts = _runs_per_cell(store)
    assert len(counts) == 8 and all(n == 1 for n in counts.values())
    ran = [int(err.split("(")[1].split(" run now")[0]) for _, err in outs]
    assert sum(ran) == 8  # every cell run by exactly one of the two


def test_status_and_export(tmp_path: Path, capsys: pytest.CaptureFixture[str], cli, tiny: list[str]) -> None:
    store = tmp_path / "s.db"
    code, _, _ = cli(
        "bench",
        "--runs",
        "dqn",
        "--maps",
        "map1",
        "--seeds",
        "0-1",
        "--experiment",
        "tiny",
        "--quiet",
        "--store",
        str(store),
        *tiny,
        capsys=capsys,
    )
    assert code == 0
    code, out, _ = cli("status", "--store", str(store), "--json", capsys=capsys)
    assert json.loads(out) == {
        "experiments": [{"name": "tiny", "done": 2, "running": 0, "failed": 0, "left": 0, "total": 2}]
    }
    code, out, _ = cli("status", "--store", str(store), capsys=capsys)
    assert "tiny" in out and "done" in out
    code, _, _ = cli("export", "--store", str(store), "--csv", str(tmp_path / "csv"), capsys=capsys)
    assert code == 0
    results = (tmp_path / "csv" / "results.csv").read_text().splitlines()
    assert results[0].startswith("experiment,label") and len(results) == 3
    curves = (tmp_path / "csv" / "curves.csv").read_text().splitlines()
    assert len(curves) == 1 + 2 * 2  # 2 seeds x 2 epochs
    assert (tmp_path / "csv" / "runs.csv").exists()
    code, _, err = cli("status", "--store", str(tmp_path / "missing.db"), capsys=capsys)
    assert code == 2 and "no such results store" in err


def test_store_of_another_schema_version_is_refused_untouched(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], cli, digest, tiny: list[str]
) -> None:
    path = tmp_path / "future.db"
    Store(path).close()
    con = sqlite3.connect(path)
    con.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    con.commit()
    con.close()
    before = digest(path)
    for args in (
        ["bench", "--runs", "dqn", *tiny],
        ["status"],
        ["leaderboard", "--out", str(tmp_path / "lb")],
        ["export", "--csv", str(tmp_path / "csv")],
    ):
        code, _, err = cli(*args, "--store", str(path), capsys=capsys)
        assert code == 2 and "schema version 99" in err and "left untouched" in err, (args, err)
    assert digest(path) == before


def test_workers_are_capped_at_the_cores_and_the_groups(capsys: pytest.CaptureFixture[str]) -> None:
    from perdpp.bench.commands.bench import capped_workers

    assert capped_workers(1_000_000, groups=1, cores=2) == 1
    assert "--workers 1000000: using 1 (1 lockstep group to run)" in capsys.readouterr().err
    assert capped_workers(8, groups=30, cores=2) == 2
    assert "--workers 8: using 2 (2 cores)" in capsys.readouterr().err
    assert capped_workers(2, groups=30, cores=2) == 2 and capsys.readouterr().err == ""


def test_claim_for_stops_claiming_in_every_worker_and_the_same_command_resumes(
    tmp_path: Path, tiny: list[str], cli, capsys: pytest.CaptureFixture[str]
) -> None:
    store = tmp_path / "window.db"
    grid = [*GRID, *tiny, "--quiet", "--store", str(store), "--workers", "2"]
    # A window of a millisecond has ended before either worker process has started.
    code, _, err = cli("bench", *grid, "--claim-for", "0.001s", capsys=capsys)
    assert code == 0, err
    assert "(0 run now, 0 already done)" in err
    assert "--claim-for 0.001s ended the claims: 6 cells left; rerun the same command to resume" in err
    assert _runs_per_cell(store) == {}
    code, _, err = cli("bench", *grid, "--claim-for", "2h", capsys=capsys)
    assert code == 0 and "(6 run now, 0 already done)" in err and "ended the claims" not in err


def test_durations_read_seconds_minutes_and_hours() -> None:
    from perdpp.bench.commands.bench import parse_duration

    assert [parse_duration(t) for t in ("5400", "90s", "90m", "1.5h", " 2H ")] == [5400, 90, 5400, 5400, 7200]
