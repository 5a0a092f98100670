"""``perdpp export --jsonl`` and ``perdpp import``: a store rebuilt from its JSON lines is the same store.

One tiny grid is trained once (two samplers, one map, two seeds, two short
epochs); every test works on copies of its store and its export.
"""

from __future__ import annotations

import csv
import gzip
import hashlib
import json
import lzma
import re
import shutil
from pathlib import Path

import pytest

from perdpp.bench.archive import JSONL_FORMAT, JSONL_SUFFIX, ROUNDED_COLUMNS, comparable, round_curve, unpack_curve
from perdpp.bench.cli import main
from perdpp.bench.revision import RESULTS_REVISION
from perdpp.bench.store import Store

TINY = [
    "--set",
    "train.epochs=2",
    "--set",
    "train.epoch_steps=100",
    "--set",
    "train.final_window=1",
    "--set",
    "agent.learning_starts=50",
    "--set",
    "env.max_episode_steps=50",
]
GRID = ["--runs", "dqn:uniform,dqn:per", "--maps", "map1", "--seeds", "0-1", "--experiment", "tiny", *TINY]


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The trained store and its export (never modified by the tests: copy them)."""
    d = tmp_path_factory.mktemp("trained")
    store, export = d / "a.db", d / f"a{JSONL_SUFFIX}"
    assert main(["bench", *GRID, "--store", str(store), "--quiet"]) == 0
    assert main(["export", "--store", str(store), "--jsonl", str(export)]) == 0
    return store, export


def _open(path: Path, mode: str):  # noqa: ANN202 - a text file object
    return (lzma.open if path.name.endswith(".xz") else gzip.open)(path, mode, encoding="utf-8")


def raw_lines(path: Path) -> list[str]:
    """The file's lines as written (curves in columns)."""
    with _open(path, "rt") as fh:
        return fh.read().splitlines()


def lines(path: Path) -> list[dict]:
    """The file's records with their curves as lists of epochs (what the store holds)."""
    recs = [json.loads(line) for line in raw_lines(path)]
    for r in recs:
        if r["kind"] == "cell":
            r["result"]["curve"] = unpack_curve(r["result"]["curve"])
    return recs


def write(path: Path, records: list[dict]) -> Path:
    with _open(path, "wt") as fh:
        for r in records:
            fh.write(json.dumps(r, sort_keys=True) + "\n")
    return path


def page(path: Path, store: Path) -> str:
    """A page's text with what differs between two stores of the same cells (path, time made) taken out."""
    return re.sub(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", "TIME", path.read_text().replace(str(store), "STORE"))


def same_table(a: Path, b: Path) -> bool:
    """Two CSV tables agree: every column exactly, a ``ROUNDED_COLUMNS`` one to the archive's precision."""
    with a.open(newline="") as fa, b.open(newline="") as fb:
        ra, rb = list(csv.DictReader(fa)), list(csv.DictReader(fb))
    if len(ra) != len(rb):
        return False
    for x, y in zip(ra, rb, strict=True):
        if list(x) != list(y):
            return False
        for k in x:
            if x[k] == y[k]:
                continue
            if k in ROUNDED_COLUMNS:
                if abs(float(x[k]) - float(y[k])) > 5e-4 * abs(float(x[k])):
                    return False
            elif k.endswith("_json"):  # an epoch's other columns as one object
                if round_curve([json.loads(x[k])]) != round_curve([json.loads(y[k])]):
                    return False
            else:
                return False
    return True


def digest(path: Path) -> str | None:
    if not path.exists():
        return None
    h = hashlib.sha256(path.read_bytes())
    wal = Path(f"{path}-wal")
    if wal.exists():
        h.update(wal.read_bytes())
    return h.hexdigest()


def test_export_holds_every_done_cell_with_its_curve(trained: tuple[Path, Path]) -> None:
    store, export = trained
    recs = lines(export)
    assert [r["kind"] for r in recs] == ["experiment"] + ["cell"] * 4
    with Store(store, create=False) as st:
        stored = {r["cell_key"]: r for r in st.runs("tiny")}
    cells = recs[1:]
    assert [c["cell_key"] for c in cells] == list(stored)  # grid order
    for c in cells:
        run_ = stored[c["cell_key"]]
        assert c["result"] == comparable("result", run_["result"]) and c["config"] == run_["config"]
        full = run_["result"]["curve"]  # the store's own run: every value in full
        for mine, theirs in zip(c["result"]["curve"], full, strict=True):
            assert {k: v for k, v in mine.items() if k not in ROUNDED_COLUMNS} == {
                k: v for k, v in theirs.items() if k not in ROUNDED_COLUMNS
            }  # every metric exactly
            for k in ROUNDED_COLUMNS & set(mine):
                assert mine[k] == theirs[k] or abs(mine[k] - theirs[k]) <= 5e-4 * abs(theirs[k])
        assert {k: v for k, v in c["result"].items() if k != "curve"} == {
            k: v for k, v in run_["result"].items() if k != "curve"
        }  # the final values exactly
        assert c["cell_key"].endswith(f"@r{RESULTS_REVISION}") and c["revision"] == RESULTS_REVISION
        assert len(c["result"]["curve"]) == 2 and "wall_s" in c["result"]
        assert c["experiments"] == [{"name": "tiny", "label": run_["label"], "variant": "", "index": cells.index(c)}]
    for text in raw_lines(export):  # compact JSON, sorted keys, this format; curves as columns
        obj = json.loads(text)
        assert text == json.dumps(obj, sort_keys=True, separators=(",", ":")) and obj["format"] == JSONL_FORMAT
        if obj["kind"] == "cell":
            assert set(obj["result"]["curve"]) == {"epochs", "columns"} and obj["result"]["curve"]["epochs"] == 2


def test_a_format_1_file_imports_to_the_same_store(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The older line format (gzip, one object per epoch), as the committed archives before format 2 hold it."""
    _, export = trained
    old = [{**r, "format": 1} for r in lines(export)]
    v1 = write(tmp_path / "v1.jsonl.gz", old)
    a, b = tmp_path / "a.db", tmp_path / "b.db"
    assert run(capsys, "import", str(export), "--store", str(a))[0] == 0
    code, _, err = run(capsys, "import", str(v1), "--store", str(b))
    assert code == 0, err
    out_a, out_b = tmp_path / f"a{JSONL_SUFFIX}", tmp_path / f"b{JSONL_SUFFIX}"
    for st, out in ((a, out_a), (b, out_b)):
        assert run(capsys, "export", "--store", str(st), "--jsonl", str(out))[0] == 0
    assert out_a.read_bytes() == out_b.read_bytes() == export.read_bytes()


def test_a_format_2_file_and_the_store_it_came_from_match_its_export(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Format 2 holds every value in full: it imports to the store format 3 rebuilds, and the trained store
    (full precision) finds its own archive's cells present, so the comparison is in the archive's precision."""
    store, export = trained
    with Store(store, create=False) as st:
        full = {r["cell_key"]: r["result"] for r in st.runs("tiny")}
    v2 = [{**r, "format": 2} for r in lines(export)]
    for r in v2:
        if r["kind"] == "cell":
            r["result"] = {**r["result"], "curve": full[r["cell_key"]]["curve"]}
    assert any(r["result"]["curve"] != c["result"]["curve"] for r, c in zip(v2[1:], lines(export)[1:], strict=True))
    b = tmp_path / "b.db"
    assert run(capsys, "import", str(write(tmp_path / "v2.jsonl.xz", v2)), "--store", str(b))[0] == 0
    again = tmp_path / f"b{JSONL_SUFFIX}"
    assert run(capsys, "export", "--store", str(b), "--jsonl", str(again))[0] == 0
    assert again.read_bytes() == export.read_bytes()
    mine = tmp_path / "a.db"
    for suffix in ("", "-wal"):
        if Path(f"{store}{suffix}").exists():
            shutil.copy(f"{store}{suffix}", f"{mine}{suffix}")
    code, out, err = run(capsys, "import", str(export), "--store", str(mine), "--json")
    assert code == 0, err
    assert json.loads(out)["present"] == 4 and json.loads(out)["imported"] == 0


def test_round_trip_gives_the_same_store(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store, export = trained
    b = tmp_path / "b.db"
    code, out, err = run(capsys, "import", str(export), "--store", str(b))
    assert code == 0, err
    assert out == f"perdpp import: 4 cells imported, 0 already present, from 1 file into {b}\n"
    again = tmp_path / f"b{JSONL_SUFFIX}"
    assert run(capsys, "export", "--store", str(b), "--jsonl", str(again))[0] == 0
    assert again.read_bytes() == export.read_bytes()
    # The CSV tables (the store's own creation time aside) and the pages are the same.
    for name, st in (("a", store), ("b", b)):
        assert run(capsys, "export", "--store", str(st), "--csv", str(tmp_path / f"csv-{name}"))[0] == 0
        assert (
            run(capsys, "leaderboard", "--store", str(st), "--out", str(tmp_path / f"lb-{name}"), "--reps", "100")[0]
            == 0
        )
    csvs = sorted(p.name for p in (tmp_path / "csv-a").iterdir())
    assert "results.csv" in csvs and "curves.csv" in csvs
    for n in csvs:
        if n not in ("meta.csv", "runs.csv"):  # runs.csv holds each run's whole result as JSON
            assert same_table(tmp_path / "csv-a" / n, tmp_path / "csv-b" / n), n
    pages = sorted(p.relative_to(tmp_path / "lb-a") for p in (tmp_path / "lb-a").rglob("*.md"))
    assert pages
    for name in pages:
        assert page(tmp_path / "lb-a" / name, store) == page(tmp_path / "lb-b" / name, b), name
    # The same grid finds every cell done: nothing is trained again.
    code, _, err = run(capsys, "bench", *GRID, "--store", str(b), "--quiet")
    assert code == 0 and "(0 run now, 4 already done)" in err, err
    with Store(b, create=False) as st:
        assert st.count_runs(live_only=False) == 4


def test_import_twice_changes_nothing(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, export = trained
    b = tmp_path / "b.db"
    assert run(capsys, "import", str(export), "--store", str(b))[0] == 0
    code, out, _ = run(capsys, "import", str(export), str(export), "--store", str(b), "--json")
    assert code == 0
    assert json.loads(out) == {
        "imported": 0,
        "present": 8,
        "replaced": 0,
        "cells": 8,
        "older_revision": 0,
        "files": 2,
        "store": str(b),
    }
    with Store(b, create=False) as st:
        assert st.count_runs(live_only=False) == 4


def test_other_results_for_a_done_cell_stop_the_import_unless_replace(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, export = trained
    recs = lines(export)
    b = tmp_path / "b.db"
    # The store holds cells 2-4; the file also brings cell 1 (new) and another result for cell 3.
    assert run(capsys, "import", str(write(tmp_path / "part.jsonl.gz", recs[:1] + recs[2:])), "--store", str(b))[0] == 0
    changed = json.loads(json.dumps(recs))
    changed[3]["result"]["final_success"] = 0.123
    other = write(tmp_path / "other.jsonl.gz", changed)
    code, out, err = run(capsys, "import", str(other), "--store", str(b))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and f"{other}:4: cell {recs[3]['cell_key']}" in err and "--replace" in err
    assert "result" in err
    with Store(b, create=False) as st:  # nothing of the file went in, not even the new cell
        assert st.count_runs() == 3 and st.count_runs(recs[1]["cell_key"]) == 0
    code, out, err = run(capsys, "import", str(other), "--store", str(b), "--replace")
    assert code == 0, err
    assert "1 cells imported, 2 already present, 1 replaced" in out
    with Store(b, create=False) as st:
        assert st.count_runs() == 4 and st.count_runs(live_only=False) == 5
        live = {r["cell_key"]: r for r in st.runs("tiny")}
    assert live[recs[3]["cell_key"]]["result"]["final_success"] == 0.123


def _broken(recs: list[dict], case: str) -> tuple[list[dict] | bytes, int, str]:
    """A damaged copy of the export: (records or raw bytes, line named, words in the message)."""
    recs = json.loads(json.dumps(recs))
    cell = recs[2]
    if case == "missing":
        del cell["result"]
        return recs, 3, "no field 'result'"
    if case == "type":
        cell["seed"] = "0"
        return recs, 3, "field 'seed'"
    if case == "revision":
        cell["revision"] = 99
        cell["cell_key"] = cell["cell_key"].replace(f"@r{RESULTS_REVISION}", "@r99")
        return recs, 3, "results revision 99 is unknown"
    if case == "key":
        cell["seed"] = cell["result"]["seed"] = 7
        return recs, 3, "does not match its config hash"
    if case == "map":
        cell["map_digest"] = cell["result"]["map_digest"] = "0" * 64
        return recs, 3, "its file changed"
    if case == "experiment":
        cell["experiments"][0]["name"] = "nowhere"
        return recs, 3, "experiment 'nowhere'"
    if case == "format":
        cell["format"] = 99
        return recs, 3, "line format 99 is not one this perdpp reads (1, 2, 3)"
    if case == "curve":
        cell["result"]["curve"][1] = 5
        return recs, 3, "curve is not a list of epoch objects"
    if case == "nan":
        cell["result"]["final_success"] = float("nan")
        return recs, 3, "result final_success is nan, not a finite number"
    if case == "hash":
        cell["config"]["agent.lr"] = 0.5
        return recs, 3, "is not the hash of the cell's config"
    if case == "columns":
        cell["result"]["curve"] = {"epochs": 2, "columns": {"epoch": [1, 2], "success_rate": [0.5]}}
        return recs, 3, "not all 2 values long"
    raw = b"".join(json.dumps(r, sort_keys=True).encode() + b"\n" for r in recs)
    if case == "json":
        lines_ = raw.split(b"\n")
        lines_[3] = lines_[3][:50]
        return b"\n".join(lines_), 4, "not JSON"
    raise AssertionError(case)


@pytest.mark.parametrize(
    "case",
    ["json", "missing", "type", "revision", "key", "map", "experiment", "format", "curve", "columns", "nan", "hash"],
)
def test_a_bad_line_is_one_line_naming_it_and_nothing_is_imported(
    case: str, trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, export = trained
    content, line, words = _broken(lines(export), case)
    bad = tmp_path / "bad.jsonl.gz"
    if isinstance(content, bytes):
        bad.write_bytes(gzip.compress(content))
    else:
        write(bad, content)
    b = tmp_path / "b.db"
    code, out, err = run(capsys, "import", str(export), str(bad), "--store", str(b))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith(f"perdpp: {bad}:{line}: ") and words in err, err
    assert not b.exists()  # the good file before it did not go in either


def test_one_cell_twice_with_other_results_leaves_no_store(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, export = trained
    changed = lines(export)
    changed[2]["result"]["final_success"] = 0.5
    other = write(tmp_path / "other.jsonl.gz", changed)
    b = tmp_path / "b.db"
    code, _, err = run(capsys, "import", str(export), str(other), "--store", str(b))
    assert code == 2 and f"{other}:3: cell {changed[2]['cell_key']} comes twice" in err, err
    assert sorted(tmp_path.iterdir()) == [other]


@pytest.mark.parametrize("case", ["plain", "cut"])
def test_a_damaged_file_is_one_line(
    case: str, trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, export = trained
    bad = tmp_path / f"bad{JSONL_SUFFIX}"
    data = export.read_bytes()
    bad.write_bytes(lzma.decompress(data) if case == "plain" else data[: len(data) // 2])
    b = tmp_path / "b.db"
    shutil.copy(trained[0], b)
    before = digest(b)
    code, _, err = run(capsys, "import", str(bad), "--store", str(b))
    assert code == 2 and err.count("\n") == 1 and str(bad) in err
    assert ("not an xz file" if case == "plain" else "cut-off") in err
    assert digest(b) == before


def test_export_selects_experiments(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store, _ = trained
    a = tmp_path / "a.db"
    shutil.copy(store, a)
    # A second experiment sharing one done cell: registered, nothing trained.
    code, _, err = run(
        capsys,
        "bench",
        "--runs",
        "dqn:uniform",
        "--maps",
        "map1",
        "--seeds",
        "0",
        "--experiment",
        "one",
        *TINY,
        "--store",
        str(a),
        "--quiet",
    )
    assert code == 0 and "(0 run now, 1 already done)" in err, err
    out = tmp_path / f"one{JSONL_SUFFIX}"
    assert run(capsys, "export", "--store", str(a), "--jsonl", str(out), "--experiment", "one")[0] == 0
    recs = lines(out)
    assert [r["kind"] for r in recs] == ["experiment", "cell"] and recs[0]["name"] == "one"
    assert [m["name"] for m in recs[1]["experiments"]] == ["one"]
    both = lines(trained[1])
    assert recs[1]["cell_key"] == both[1]["cell_key"]
    code, _, err = run(capsys, "export", "--store", str(a), "--jsonl", str(out), "--experiment", "nope")
    assert code == 2 and "'nope': not in the store" in err
    code, _, err = run(capsys, "export", "--store", str(a), "--jsonl", str(tmp_path / "x.jsonl"))
    assert code == 2 and f"must end {JSONL_SUFFIX}" in err


def test_a_grid_run_in_pieces(trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Half the grid imported on a fresh store: bench runs the other half only, and the pieces merge back."""
    store, export = trained
    recs = lines(export)
    half = write(tmp_path / "half.jsonl.gz", [recs[0], recs[1], recs[3]])
    b = tmp_path / "b.db"
    assert run(capsys, "import", str(half), "--store", str(b))[0] == 0
    code, _, err = run(capsys, "bench", *GRID, "--store", str(b), "--quiet")
    assert code == 0 and "(2 run now, 2 already done)" in err, err
    with Store(b, create=False) as st:
        runs_b = st.runs("tiny")
    assert [r["cell_key"] for r in runs_b] == [r["cell_key"] for r in recs[1:]]  # grid order
    piece = tmp_path / f"piece{JSONL_SUFFIX}"
    assert run(capsys, "export", "--store", str(b), "--jsonl", str(piece))[0] == 0
    # Back on a store that holds only the first piece: its cells are there, the new ones go in.
    c = tmp_path / "c.db"
    assert run(capsys, "import", str(half), "--store", str(c))[0] == 0
    code, out, err = run(capsys, "import", str(piece), "--store", str(c))
    assert code == 0, err
    assert "2 cells imported, 2 already present" in out
    # The original store trained those two cells itself: other runs of them (other timings
    # and workers), so they are conflicts, named, and nothing goes in.
    a = tmp_path / "a.db"
    shutil.copy(store, a)
    code, out, err = run(capsys, "import", str(piece), "--store", str(a))
    assert code == 2 and f"{piece}:3: cell {recs[2]['cell_key']} is already in" in err, err


def test_a_folder_of_pieces_adds_each_session_once(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Export into a folder twice around a bench: the second piece holds only the new cells, a third export
    writes nothing, and the folder imports to a store that exports what the store it came from exports."""
    store, export = trained
    recs = lines(export)
    half = write(tmp_path / "half.jsonl.gz", [recs[0], recs[1], recs[3]])
    b, arc = tmp_path / "b.db", tmp_path / "arc"
    assert run(capsys, "import", str(half), "--store", str(b))[0] == 0
    code, out, err = run(capsys, "export", "--store", str(b), "--jsonl", f"{arc}/")
    assert code == 0 and f"wrote {arc / '001.jsonl.xz'} (2 done cells" in out and "0 more are in" in out, err
    assert run(capsys, "bench", *GRID, "--store", str(b), "--quiet")[0] == 0
    code, out, err = run(capsys, "export", "--store", str(b), "--jsonl", str(arc))  # an existing folder
    assert code == 0 and f"wrote {arc / '002.jsonl.xz'} (2 done cells" in out and "2 more are in" in out, err
    assert {r["cell_key"] for r in lines(arc / "002.jsonl.xz") if r["kind"] == "cell"} == {
        recs[2]["cell_key"],
        recs[4]["cell_key"],
    }
    code, out, _ = run(capsys, "export", "--store", str(b), "--jsonl", f"{arc}/")
    assert (
        code == 0 and "nothing new" in out and sorted(p.name for p in arc.iterdir()) == ["001.jsonl.xz", "002.jsonl.xz"]
    )
    c = tmp_path / "c.db"
    code, out, err = run(capsys, "import", f"{arc}/", "--store", str(c))
    assert code == 0 and "4 cells imported, 0 already present, from 2 files" in out, err
    whole_b, whole_c = tmp_path / f"wb{JSONL_SUFFIX}", tmp_path / f"wc{JSONL_SUFFIX}"
    assert run(capsys, "export", "--store", str(b), "--jsonl", str(whole_b))[0] == 0
    assert run(capsys, "export", "--store", str(c), "--jsonl", str(whole_c))[0] == 0
    assert raw_lines(whole_b) == raw_lines(whole_c)
    # The original store trained every cell itself: its own runs of the cells b trained stop it, naming the piece.
    code, out, err = run(capsys, "export", "--store", str(store), "--jsonl", f"{arc}/")
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert f"002.jsonl.xz: holds cell {recs[2]['cell_key']} with other results" in err
    assert sorted(p.name for p in arc.iterdir()) == ["001.jsonl.xz", "002.jsonl.xz"]


def test_folder_mistakes_are_one_line(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store, _ = trained
    empty = tmp_path / "empty"
    empty.mkdir()
    code, out, err = run(capsys, "import", str(empty), "--store", str(tmp_path / "x.db"))
    assert code == 2 and err.count("\n") == 1 and "a folder with no export files" in err, err
    assert not (tmp_path / "x.db").exists()
    plain = tmp_path / "plain"
    plain.write_text("x")
    code, _, err = run(capsys, "export", "--store", str(store), "--jsonl", f"{plain}/")
    assert code == 2 and err.count("\n") == 1 and "is a file, not a folder of pieces" in err, err


def test_an_older_results_revision_is_imported_and_said(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, export = trained
    recs = lines(export)
    old = json.loads(json.dumps(recs[1]))
    old["revision"] = 1
    old["cell_key"] = old["cell_key"].removesuffix(f"@r{RESULTS_REVISION}")
    old["experiments"] = []
    f = write(tmp_path / "old.jsonl.gz", [recs[0], old])
    b = tmp_path / "b.db"
    code, out, err = run(capsys, "import", str(f), "--store", str(b))
    assert code == 0, err
    assert "1 cells imported" in out and f"1 of an older results revision than this code's {RESULTS_REVISION}" in out
    with Store(b, create=False) as st:
        assert st.count_runs(old["cell_key"]) == 1


@pytest.mark.parametrize("where", ["folder", "under a file", "not a store"])
def test_a_store_that_cannot_take_the_cells_is_one_line(
    where: str, trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, export = trained
    plain = tmp_path / "plain"
    plain.write_text("x" * 200)
    target = {"folder": tmp_path, "under a file": plain / "s.db", "not a store": plain}[where]
    code, out, err = run(capsys, "import", str(export), "--store", str(target))
    assert code == 2 and out == "" and err.count("\n") == 1 and str(target) in err, err
    assert plain.read_text() == "x" * 200
