"""The maze generator: determinism, solvability, density, families."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perdpp import envs
from perdpp.envs import generate, solve

# sha256 of to_text() for fixed arguments. They guard "identical output on any
# machine": PCG64's stream and the draw order are fixed, so a change here means
# every published family member changed, which must be a new env version.
PINNED = {
    (16, 16, 0.15, 0, "uniform"): "08860c2bd1382508766a14179c7ab01219a58df57ba833746eb7fecd129669ff",
    (16, 16, 0.25, 3, "rooms"): "d7f318368d063c0ab15dfdbd2eb0e095a19b0c8748dbb26c5b01d3bd7e70bcff",
}


def test_same_arguments_same_map() -> None:
    for args in PINNED:
        assert generate(*args).digest() == generate(*args).digest()
    assert generate(16, 16, 0.2, 1).digest() != generate(16, 16, 0.2, 2).digest()


def test_output_is_pinned() -> None:
    for args, digest in PINNED.items():
        assert generate(*args).digest() == digest, args


@settings(max_examples=40, deadline=None)
@given(
    h=st.integers(4, 40),
    w=st.integers(4, 40),
    density=st.floats(0.0, 0.4),
    seed=st.integers(0, 10**6),
    layout=st.sampled_from(envs.LAYOUTS),
)
def test_always_solvable_with_corner_start_and_goal(h: int, w: int, density: float, seed: int, layout: str) -> None:
    maze = generate(h, w, density, seed, layout)
    assert (maze.height, maze.width) == (h, w)
    assert maze.start == (0, 0) and maze.goal == (h - 1, w - 1)
    assert solve(maze).length >= max(h, w) - 1
    envs.parse_map(maze.to_text())  # a valid map file


@pytest.mark.parametrize("density", [0.0, 0.1, 0.2, 0.3, 0.4])
def test_uniform_density_is_as_asked(density: float) -> None:
    for seed in range(5):
        maze = generate(32, 32, density, seed)
        assert maze.density == pytest.approx(density, abs=0.5 / (32 * 32))


@pytest.mark.parametrize("density", [0.3, 0.4])
def test_rooms_density_is_as_asked_above_the_walls(density: float) -> None:
    for seed in range(5):
        maze = generate(32, 32, density, seed, "rooms")
        assert maze.density == pytest.approx(density, abs=0.5 / (32 * 32))


def test_rooms_have_walls_even_at_zero_density() -> None:
    maze = generate(32, 32, 0.0, 0, "rooms")
    assert 0.05 < maze.density < 0.3
    assert solve(maze).length >= 31


@pytest.mark.parametrize(
    ("args", "pattern"),
    [
        ((3, 16, 0.1, 0), "height"),
        ((16, 257, 0.1, 0), "width"),
        ((16, 16, 1.0, 0), "density"),
        ((16, 16, -0.1, 0), "density"),
        ((16, 16, 0.1, -1), "seed"),
        ((16, 16, 0.1, 0, "spiral"), "layout"),
        ((4, 4, 0.85, 0), "no solvable"),
    ],
)
def test_bad_arguments(args: tuple, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        generate(*args)


def test_families() -> None:
    assert {"sparse16", "dense16", "rooms16", "sparse24", "sparse32", "rooms32"} <= set(envs.FAMILIES)
    for fam in envs.FAMILIES.values():
        assert not set(fam.train_seeds) & set(fam.eval_seeds)
        assert len(fam.eval_seeds) == 20
        for seed in fam.eval_seeds[:3]:
            m = fam.member(seed)
            assert m.name == f"{fam.name}@{seed}"
            assert (m.height, m.width) == (fam.height, fam.width)
            assert m.density == pytest.approx(fam.density, abs=0.01)
    assert envs.FAMILIES["dense16"].density > envs.FAMILIES["sparse16"].density


def test_given_start_and_goal_are_kept_free_and_reachable() -> None:
    maze = generate(16, 16, 0.3, 5, start=(1, 1), goal=(14, 14))
    assert (maze.start, maze.goal) == ((1, 1), (14, 14))
    assert int(maze.grid.sum()) == 77 and not maze.grid[1, 1] and not maze.grid[14, 14]
    assert solve(maze).path[-1] == (14, 14)
    assert "start=(1, 1), goal=(14, 14)" in maze.source
    rooms = generate(16, 16, 0.25, 3, "rooms", start=(4, 4), goal=(12, 3))
    assert not rooms.grid[4, 4] and not rooms.grid[12, 3]
    with pytest.raises(ValueError, match="outside"):
        generate(8, 8, 0.1, 0, start=(8, 0))
    with pytest.raises(ValueError, match="same cell"):
        generate(8, 8, 0.1, 0, start=(2, 2), goal=(2, 2))
