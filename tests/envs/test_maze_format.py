"""The map text format: parsing, each documented error, and load_map's forms."""

from __future__ import annotations

import re

import numpy as np
import pytest

from perdpp import envs
from perdpp.envs.maze_map import SINGLE_AGENT_CHARS, parse_map

GOOD = """\
; a comment
S..#
.#..

....
..#G
"""


def test_parse_good_map() -> None:
    m = parse_map(GOOD, source="good.txt")
    assert m.name == "good"
    assert (m.height, m.width) == (4, 4)
    assert m.start == (0, 0) and m.goal == (3, 3)
    assert m.grid.dtype == bool and m.grid.sum() == 3
    assert not m.grid.flags.writeable
    with pytest.raises(ValueError):
        m.grid[0, 0] = True


def test_roundtrip_and_digest() -> None:
    m = parse_map(GOOD)
    again = parse_map(m.to_text(), name=m.name)
    assert again == m
    assert again.digest() == m.digest()
    assert len(m.digest()) == 64
    other = parse_map(GOOD.replace("S..#", "S...", 1))
    assert other.digest() != m.digest()


def _expect(text: str, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        parse_map(text, source="bad.txt")


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("", r"^bad\.txt: empty map"),
        ("; only a comment\n\n", r"^bad\.txt: empty map"),
        ("S...\n...\n...G\n....\n", r"^bad\.txt:2: ragged rows: this row has 3 cells, line 1 has 4"),
        ("S...\n..x.\n...G\n....\n", r"^bad\.txt:2:3: unknown character 'x'"),
        ("....\n....\n...G\n....\n", r"^bad\.txt: no start"),
        ("S...\n....\n..S.\n...G\n", r"^bad\.txt:3:3: several starts"),
        ("S...\n....\n....\n....\n", r"^bad\.txt: no goal"),
        ("S..G\n....\n....\n...G\n", r"^bad\.txt:4:4: several goals"),
        ("S.#.\n####\n....\n...G\n", r"^bad\.txt:4:4: goal \(3, 3\) \(row, col\) is unreachable from start \(0, 0\)"),
        ("S..\n...\n..G\n", r"^bad\.txt: map is 3x3; each side must be 4\.\.256"),
        ("S" + "." * 256 + "G\n" + "." * 258 + "\n" * 1 + ("." * 258 + "\n") * 2, r"^bad\.txt: map is 4x258"),
    ],
    ids=[
        "empty",
        "comments-only",
        "ragged",
        "unknown-char",
        "no-start",
        "several-starts",
        "no-goal",
        "several-goals",
        "unreachable",
        "too-small",
        "too-wide",
    ],
)
def test_bad_maps(text: str, pattern: str) -> None:
    _expect(text, pattern)


def test_too_tall() -> None:
    rows = ["S" + "." * 3] + ["...."] * 255 + ["...G"]
    _expect("\n".join(rows) + "\n", r"map is 257x4")


def test_letters_rejected_by_single_agent_loader_but_extensible() -> None:
    text = "S..A\n....\n....\n...G\n"
    _expect(text, r"^bad\.txt:1:4: unknown character 'A'")
    m = parse_map(text, allowed=SINGLE_AGENT_CHARS | {"A"})
    assert not m.grid[0, 3]


def test_diagonal_gap_is_reachable() -> None:
    # The dynamics check only a diagonal move's destination: S can squeeze
    # between two diagonally touching obstacles.
    m = parse_map("S#..\n#G..\n....\n....\n")
    assert envs.solve(m).length == 1


def test_load_map_forms(tmp_path) -> None:
    assert envs.paper_maps() == ("map1", "map2", "map3")
    for name in envs.paper_maps():
        m = envs.load_map(name)
        assert m.name == name and (m.height, m.width) == (16, 16)
    fam = envs.load_map("sparse16@3")
    assert fam.name == "sparse16@3"
    assert fam == envs.FAMILIES["sparse16"].member(3)
    path = tmp_path / "mine.txt"
    path.write_text(GOOD)
    assert envs.load_map(path).name == "mine"
    assert envs.load_map(str(path)) == envs.load_map(path)


@pytest.mark.parametrize("spec", ["map4", "nope.txt", "bogus@1"])
def test_load_map_unknown_lists_valid_forms(spec: str) -> None:
    with pytest.raises(ValueError) as info:
        envs.load_map(spec)
    msg = str(info.value)
    assert "map1, map2, map3" in msg and "sparse16" in msg and "<family>@<seed>" in msg


def test_load_map_bad_seed_and_bad_file(tmp_path) -> None:
    with pytest.raises(ValueError, match="bad seed 'x'"):
        envs.load_map("sparse16@x")
    bad = tmp_path / "bad.txt"
    bad.write_text("S..\n")
    with pytest.raises(ValueError, match=re.escape(str(bad)) + ": map is 1x3"):
        envs.load_map(bad)
    with pytest.raises(ValueError, match="not a file"):
        envs.load_map(tmp_path)
    binary = tmp_path / "bin.txt"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ValueError, match="cannot read map file"):
        envs.load_map(binary)


def test_mazemap_validates() -> None:
    grid = np.zeros((4, 4), dtype=bool)
    grid[1, 1] = True
    with pytest.raises(ValueError, match="obstacle"):
        envs.MazeMap("x", grid, (1, 1), (3, 3))
    with pytest.raises(ValueError, match="outside"):
        envs.MazeMap("x", grid, (0, 0), (4, 3))
    with pytest.raises(ValueError, match="same cell"):
        envs.MazeMap("x", grid, (0, 0), (0, 0))


def test_pickled_map_stays_read_only() -> None:
    import pickle

    m = envs.load_map("map3")
    clone = pickle.loads(pickle.dumps(m))
    assert clone == m and clone.source == m.source
    assert not clone.grid.flags.writeable
