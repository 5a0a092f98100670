"""Version 1 of the paper maps: the criteria C0-C6 on the canonical maps and the families' members."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from perdpp import envs
from perdpp.envs import criteria as C
from perdpp.envs import paper_families as P

MEMBERS = 20


def _measures(name: str) -> C.Measures:
    return C.measure(envs.load_map(name))


@pytest.fixture(scope="module")
def refs() -> tuple[C.Measures, C.Measures]:
    return _measures("map1"), _measures("map2")


@pytest.mark.parametrize("role", C.ROLES)
def test_canonical_maps_meet_every_criterion(role: int, refs) -> None:
    verdicts = C.check(role, _measures(f"map{role}"), *refs)
    applies = {"C0", "C1", "C2"} | ({"C5", "C6"} if role == 3 else {"C3", "C4"})
    for v in verdicts:
        if v.criterion in applies:
            assert v.holds is True, v
        else:
            assert v.holds is None, v


@pytest.mark.parametrize("role", C.ROLES)
def test_files_are_the_rule_s_canonical_draws(role: int) -> None:
    stored = envs.load_map(f"map{role}-v1")
    drawn = P.draw(role, P.canonical_seed(role))
    assert np.array_equal(stored.grid, drawn.grid)
    assert (stored.start, stored.goal) == (drawn.start, drawn.goal)
    assert envs.load_map(f"map{role}").digest() == stored.digest()
    assert envs.load_map(f"paper{role}@0").digest() == stored.digest()
    assert envs.load_map(f"map{role}-v0").digest() != stored.digest()


def _scan(role: int, refs: tuple[C.Measures, C.Measures], count: int) -> list[int]:
    """The first ``count`` draw seeds meeting every criterion: the rule, re-run apart from the family's cache."""
    found: list[int] = []
    seed = 0
    while len(found) < count:
        if C.all_hold(C.check(role, C.measure(P.draw(role, seed)), *refs)):
            found.append(seed)
        seed += 1
    return found


@pytest.mark.parametrize("role", C.ROLES)
def test_first_members_meet_every_criterion_in_seed_order(role: int, refs) -> None:
    fam = P.PAPER_FAMILIES[f"paper{role}"]
    seeds = [fam.draw_seed(k) for k in range(MEMBERS)]
    assert seeds == _scan(role, refs, MEMBERS)  # no passing draw skipped, none admitted that fails
    for k in range(MEMBERS):
        maze = envs.load_map(f"paper{role}@{k}")
        assert maze.name == f"paper{role}@{k}" and f"seed={seeds[k]}" in maze.source
        assert C.all_hold(C.check(role, C.measure(maze), *refs))


def test_canonical_map1_is_chosen_without_comparisons() -> None:
    # The rule's order: Map 1 first on its own, then Map 2 against it, then Map 3 against both.
    assert P.canonical_references(1) == (None, None)
    first = next(s for s in range(100) if C.all_hold(C.check(1, C.measure(P.draw(1, s)))))
    assert first == P.canonical_seed(1)


def test_paper3_draws_force_the_lower_left_and_vary() -> None:
    digests = set()
    for seed in range(10):
        maze = P.draw_trap(seed)
        assert maze.grid[8, 8:].all()  # the fixed wall
        assert C.every_route_enters(maze, C.quadrant_masks(16, 16)["lower_left"])
        digests.add(maze.digest())
    assert len(digests) == 10
    assert P.draw_trap(3).digest() == P.draw_trap(3).digest()


def test_names_versions_and_roles() -> None:
    for role in C.ROLES:
        for name in (f"map{role}", f"map{role}-v1", f"map{role}-v0", f"paper{role}@3"):
            assert envs.catalog.paper_role(name) == role
            assert envs.load_map(name).name == name
    assert envs.catalog.paper_role("sparse16@3") is None
    assert envs.catalog.paper_role("map4") is None


@pytest.mark.parametrize(
    ("spec", "needle"),
    [
        ("paper1@x", "bad member index"),
        ("paper2@1000", "member index must be an integer in 0..999"),
        ("map1-v9", "unknown map"),
    ],
)
def test_bad_paper_names(spec: str, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        envs.load_map(spec)


def test_readme_table_matches_the_maps() -> None:
    readme = resources.files("perdpp.envs").joinpath("maps", "README.md").read_text()
    for role in C.ROLES:
        maze = envs.load_map(f"map{role}")
        m = C.measure(maze)
        sol = envs.solve(maze)
        row = next(line for line in readme.splitlines() if line.startswith(f"| `map{role}-v1.txt` |"))
        assert f"draw seed {P.canonical_seed(role)} |" in row
        assert f"| {int(maze.grid.sum())} | {100 * maze.density:.1f}% |" in row
        assert (
            f"| {sol.length} / {sol.turns} | {m.routes} | {m.start_free_neighbours} | {m.myopic_success:.3f} |" in row
        )
        assert f"{m.descent_end} |" in row
        optimal_row = next(line for line in readme.splitlines() if line.startswith(f"| `map{role}` |"))
        for gamma in (0.8, 0.9, 0.95):
            o = envs.reward_optimal(maze, gamma)
            shown = f"loops ({o.cycle_length}-move cycle)" if o.loops else f"{o.length} moves, {o.turns} turns"
            assert f"{shown}; {o.success_with_exploration:.3f}" in optimal_row, (role, gamma)
