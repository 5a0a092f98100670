"""The letters map format, agent placement on single-agent maps, and agent-count errors."""

from __future__ import annotations

import numpy as np
import pytest

from perdpp import envs
from perdpp.envs.multi import MultiMazeEnv, capacity, is_letters_map, load_multi_map, parse_multi_map, place_agents


def test_parse_letters_map() -> None:
    m = parse_multi_map("; c\nB..a\n.#..\n....\nA..b\n", source="two.txt")
    assert m.name == "two" and m.labels == ("A", "B") and m.num_agents == 2
    assert m.starts.tolist() == [[3, 0], [0, 0]] and m.goals.tolist() == [[0, 3], [3, 3]]
    assert m.grid[1, 1] and not m.grid[0, 1]
    assert parse_multi_map(m.to_text(), source="two.txt") == m
    assert not m.starts.flags.writeable


def test_letters_s_and_g_are_agents_in_a_letters_map() -> None:
    m = parse_multi_map("S..s\n....\n....\nG..g\n")
    assert m.labels == ("G", "S")
    assert is_letters_map("S..s\n") and is_letters_map("A...\n") and not is_letters_map("S..G\n;a comment\n")


def test_built_in_maps() -> None:
    pair, cross = load_multi_map("multi_pair"), load_multi_map("multi_cross")
    assert (pair.num_agents, cross.num_agents) == (2, 3)
    assert (pair.height, pair.width, cross.height, cross.width) == (6, 6, 9, 9)
    assert [envs.solve(pair.agent_maze(i)).length for i in range(2)] == [5, 4]
    assert load_multi_map("multi_cross", k=2).labels == ("A", "B")


BAD = {
    "unknown char": ("A..a\n.?..\n....\n....\n", r"^bad\.txt:2:2: unknown character '\?'"),
    "duplicate start": (
        "A..a\n....\nA...\n....\n",
        r"^bad\.txt:3:1: start 'A' appears twice \(first at line 1, column 1\)",
    ),
    "duplicate goal": ("A..a\n....\n...a\n....\n", r"^bad\.txt:3:4: goal 'a' appears twice"),
    "start without goal": ("A..a\n....\n.B..\n....\n", r"^bad\.txt:3:2: start 'B' has no goal 'b'"),
    "goal without start": ("A..a\n....\n..c.\n....\n", r"^bad\.txt:3:3: goal 'c' has no start 'C'"),
    "unreachable goal": (
        "A..a\n....\n####\nB#.b\n",
        r"^bad\.txt:4:4: goal 'b' \(3, 3\) \(row, col\) is unreachable from start 'B'",
    ),
    "ragged": ("A..a\n...\n....\n....\n", r"^bad\.txt:2: ragged rows"),
    "too small": ("Aa.\n...\n...\n", r"^bad\.txt: map is 3x3"),
    "empty": ("; nothing\n", r"^bad\.txt: no agents"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_letters_maps(case: str) -> None:
    text, pattern = BAD[case]
    with pytest.raises(ValueError, match=pattern):
        parse_multi_map(text, source="bad.txt")


def test_bad_file_through_the_env(tmp_path) -> None:
    path = tmp_path / "bad.txt"
    path.write_text("A..a\n....\n....\n..b.\n")
    with pytest.raises(ValueError, match=r"bad\.txt:4:3: goal 'b' has no start 'B'"):
        MultiMazeEnv(str(path))
    with pytest.raises(ValueError, match="unknown map 'no/such.txt'.*multi-agent map"):
        MultiMazeEnv("no/such.txt")


def _tiny() -> envs.MazeMap:
    """Free components {(0,0)}, {(0,2), (0,3)}, {(3,2), (3,3)}: room for two agents."""
    grid = np.array([[c == "#" for c in row] for row in ".#..\n####\n####\n##..".split("\n")])
    return envs.MazeMap(name="tiny", grid=grid, start=(0, 2), goal=(0, 3))


@pytest.mark.parametrize("k", [0, -1])
def test_too_few_agents(k: int) -> None:
    with pytest.raises(ValueError, match=f"number of agents must be at least 1, got {k}"):
        MultiMazeEnv("map1", k=k)
    with pytest.raises(ValueError, match="at least 1"):
        MultiMazeEnv("multi_cross", k=k)


def test_more_agents_than_letters_or_cells() -> None:
    with pytest.raises(ValueError, match=r"4 agents do not fit: map 'multi_cross' \(3 letter pairs\) allows at most 3"):
        MultiMazeEnv("multi_cross", k=4)
    tiny = _tiny()
    assert capacity(tiny) == 2
    place_agents(tiny, 2, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"3 agents do not fit: map 'tiny' \(2 start/goal pairs"):
        place_agents(tiny, 3, np.random.default_rng(0))
    with pytest.raises(ValueError, match="must be an integer"):
        MultiMazeEnv("map1", k=2.5)  # type: ignore[arg-type]


@pytest.mark.parametrize("seed", range(20))
def test_placement_is_distinct_free_reachable_and_seeded(seed: int) -> None:
    maze = envs.load_map("map1")
    m = place_agents(maze, 8, np.random.default_rng(seed))
    cells = [tuple(c) for c in np.concatenate([m.starts, m.goals]).tolist()]
    assert len(set(cells)) == 16 and not any(maze.grid[c] for c in cells)
    for i in range(8):
        assert envs.solve(m.agent_maze(i)).length >= 1
    again = place_agents(maze, 8, np.random.default_rng(seed))
    assert again.to_text() == m.to_text()


def test_placement_pairs_within_components() -> None:
    tiny = _tiny()
    for seed in range(10):
        m = place_agents(tiny, 2, np.random.default_rng(seed))
        assert all(m.starts[i, 0] == m.goals[i, 0] for i in range(2))  # rows 0 and 3 are the two pairs
        assert [0, 0] not in m.starts.tolist() + m.goals.tolist()  # the isolated cell is never used
