"""Input files a user can get wrong in odd ways: each is one line, exit 2, or simply works."""

from __future__ import annotations

import os
from pathlib import Path

from perdpp import envs


def _one_line(err: str, *needles: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], (n, err)
    return lines[0]


def test_binary_experiment_file_is_one_line(tmp_path: Path, capsys, cli) -> None:
    f = tmp_path / "grid.toml"
    f.write_bytes(b"\x89PNG\r\n\x1a\n" + os.urandom(200))
    code, _, err = cli("bench", "--config", str(f), "--store", str(tmp_path / "s.db"), "--dry-run", capsys=capsys)
    assert code == 2
    _one_line(err, str(f), "not UTF-8 text")
    assert not (tmp_path / "s.db").exists()


def test_binary_space_file_is_one_line(tmp_path: Path, capsys, cli) -> None:
    f = tmp_path / "space.toml"
    f.write_bytes(b"\xff\xfe" + os.urandom(100))
    code, _, err = cli("tune", "--space", str(f), "--storage", str(tmp_path / "t.log"), capsys=capsys)
    assert code == 2
    _one_line(err, str(f), "not UTF-8 text")


def test_experiment_file_with_a_byte_order_mark_reads(tmp_path: Path, capsys, cli) -> None:
    f = tmp_path / "grid.toml"
    f.write_bytes(b"\xef\xbb\xbf" + b'runs = ["dqn"]\nmaps = ["map1"]\nseeds = "0"\n')
    code, _, err = cli("bench", "--config", str(f), "--dry-run", capsys=capsys)
    assert code == 0, err


def test_map_with_a_byte_order_mark_reads_like_the_same_map_without(tmp_path: Path) -> None:
    src = tmp_path / "plain.txt"
    src.write_text("; a small map\n#....\nS..#.\n.#...\n...#G\n", encoding="utf-8")
    plain = envs.load_map(str(src))
    f = tmp_path / "bom.txt"
    f.write_bytes(b"\xef\xbb\xbf" + src.read_bytes())
    bom = envs.load_map(str(f))
    assert (bom.grid == plain.grid).all() and (bom.start, bom.goal) == (plain.start, plain.goal)
