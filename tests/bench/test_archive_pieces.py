"""The pieces of an archive folder: their order, the next piece's name, and what makes two cell lines one run."""

from __future__ import annotations

from pathlib import Path

import pytest

from perdpp.bench.archive import ArchiveFileError, content, expand, next_piece, pack_curve, pieces


def touch(folder: Path, *names: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for n in names:
        (folder / n).write_bytes(b"")


def test_pieces_are_the_export_files_in_name_order(tmp_path: Path) -> None:
    touch(tmp_path, "002.jsonl.xz", "001.jsonl.xz", "old.jsonl.gz", "notes.txt", "010.jsonl.xz")
    (tmp_path / "sub.jsonl.xz").mkdir()
    assert [p.name for p in pieces(tmp_path)] == ["001.jsonl.xz", "002.jsonl.xz", "010.jsonl.xz", "old.jsonl.gz"]


def test_the_next_piece_follows_the_highest_number(tmp_path: Path) -> None:
    assert next_piece(tmp_path) == tmp_path / "001.jsonl.xz"
    touch(tmp_path, "001.jsonl.xz", "009.jsonl.xz", "extra.jsonl.xz")
    assert next_piece(tmp_path) == tmp_path / "010.jsonl.xz"
    touch(tmp_path, "999.jsonl.xz")
    assert next_piece(tmp_path) == tmp_path / "1000.jsonl.xz"


def test_expand_puts_each_folder_s_pieces_in_its_place(tmp_path: Path) -> None:
    touch(tmp_path / "a", "001.jsonl.xz", "002.jsonl.xz")
    single = tmp_path / "one.jsonl.xz"
    single.write_bytes(b"")
    got = expand([single, f"{tmp_path / 'a'}/"])
    assert got == [single, tmp_path / "a" / "001.jsonl.xz", tmp_path / "a" / "002.jsonl.xz"]
    (tmp_path / "empty").mkdir()
    with pytest.raises(ArchiveFileError, match="a folder with no export files"):
        expand([tmp_path / "empty"])


def test_content_reads_a_packed_curve_as_its_epochs() -> None:
    curve = [{"epoch": 1, "loss": 0.5}, {"epoch": 2, "loss": 0.25}]
    cell = {"cell_key": "k", "seed": 0, "result": {"final_success": 0.5, "curve": curve}, "run": {"worker": "w"}}
    packed = {**cell, "result": {**cell["result"], "curve": pack_curve(curve)}}
    assert packed["result"]["curve"] != curve and content(packed) == content(cell)
    other = {**cell, "run": {"worker": "v"}}  # the same numbers from another run
    assert content(other) != content(cell)
    # Fields that are not content (where the cell lies in the store and its experiments) do not count.
    assert content({**cell, "run_id": 7, "experiments": [{"name": "e"}]}) == content(cell)
