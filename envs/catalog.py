"""Named maps: the three paper maps, generated families, and map files.

``load_map`` accepts, in this order:

* a paper map name: ``"map1"``, ``"map2"``, ``"map3"`` (the latest version),
  or a versioned one, ``"map1-v0"`` .. ``"map3-v1"`` (files
  ``envs/maps/map<N>-v<V>.txt``; see ``envs/maps/README.md``);
* a generated family member ``"<family>@<seed>"``, e.g. ``"sparse16@3"``:
  ``generate`` with the family's size, density and layout and that seed;
* a paper family member ``"paper<N>@<k>"``, e.g. ``"paper1@4"``: the k-th
  (0-based) draw meeting Map N's criteria (:mod:`envs.paper_families`);
* a path to a map file in the text format (see :mod:`envs.maze_map`).

Families (size, obstacle density, layout); each has training seeds 0..999 and
the fixed evaluation seeds 10000..10019, disjoint from them:

=========  =======  =======  =======
family     size     density  layout
=========  =======  =======  =======
sparse16   16x16    0.15     uniform
dense16    16x16    0.30     uniform
rooms16    16x16    0.25     rooms
sparse24   24x24    0.15     uniform
sparse32   32x32    0.15     uniform
rooms32    32x32    0.25     rooms
=========  =======  =======  =======
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from perdpp.envs.generator import generate
from perdpp.envs.maze_map import MazeMap, parse_map
from perdpp.envs.paper_families import PAPER_FAMILIES

#: The paper maps' names; each means its latest version (:data:`PAPER_MAP_VERSION`).
PAPER_MAPS: tuple[str, ...] = ("map1", "map2", "map3")
#: Versions of the paper maps: v0 the first reconstruction, v1 chosen by the criteria C0-C6.
PAPER_MAP_VERSIONS: tuple[str, ...] = ("v0", "v1")
PAPER_MAP_VERSION = PAPER_MAP_VERSIONS[-1]
#: Every versioned paper map name, e.g. ``"map1-v0"``.
VERSIONED_PAPER_MAPS: tuple[str, ...] = tuple(f"{m}-{v}" for v in PAPER_MAP_VERSIONS for m in PAPER_MAPS)

TRAIN_SEEDS: tuple[int, ...] = tuple(range(1000))
EVAL_SEEDS: tuple[int, ...] = tuple(range(10000, 10020))


@dataclass(frozen=True)
class Family:
    """A family of generated mazes: one generator setting, many seeds.

    Attributes:
        name: registry key, e.g. ``"sparse16"``; members are ``"<name>@<seed>"``.
        height, width: grid size in cells.
        density: target obstacle fraction passed to :func:`envs.generate`.
        layout: ``"uniform"`` or ``"rooms"``.
        train_seeds: seeds for training mazes.
        eval_seeds: fixed seeds for evaluation mazes (disjoint from training).
    """

    name: str
    height: int
    width: int
    density: float
    layout: str
    train_seeds: tuple[int, ...] = TRAIN_SEEDS
    eval_seeds: tuple[int, ...] = EVAL_SEEDS

    def member(self, seed: int) -> MazeMap:
        """The family's maze for ``seed`` (any non-negative integer), named ``name@seed``."""
        return _member(self, int(seed))

    @property
    def env_id(self) -> str:
        """The Gymnasium id, e.g. ``perdpp/Maze-Sparse16-v0``."""
        return f"perdpp/Maze-{self.name.capitalize()}-v0"


@functools.lru_cache(maxsize=512)
def _member(family: Family, seed: int) -> MazeMap:
    maze = generate(family.height, family.width, family.density, seed, family.layout)
    return MazeMap(
        name=f"{family.name}@{seed}",
        grid=maze.grid,
        start=maze.start,
        goal=maze.goal,
        source=maze.source,
    )


FAMILIES: dict[str, Family] = {
    f.name: f
    for f in (
        Family("sparse16", 16, 16, 0.15, "uniform"),
        Family("dense16", 16, 16, 0.30, "uniform"),
        Family("rooms16", 16, 16, 0.25, "rooms"),
        Family("sparse24", 24, 24, 0.15, "uniform"),
        Family("sparse32", 32, 32, 0.15, "uniform"),
        Family("rooms32", 32, 32, 0.25, "rooms"),
    )
}


def paper_maps() -> tuple[str, ...]:
    """Names of the three paper maps: ``("map1", "map2", "map3")``."""
    return PAPER_MAPS


def paper_role(spec: str) -> int | None:
    """The paper map (1, 2, 3) a name plays: ``map2``, ``map2-v0``, ``paper2@5`` give 2; None for other maps."""
    text = str(spec)
    if text in PAPER_MAPS or text in VERSIONED_PAPER_MAPS:
        return int(text[3])
    family, at, _ = text.partition("@")
    if at and family in PAPER_FAMILIES:
        return PAPER_FAMILIES[family].role
    return None


@functools.cache
def _paper_map(name: str) -> MazeMap:
    versioned = name if name in VERSIONED_PAPER_MAPS else f"{name}-{PAPER_MAP_VERSION}"
    text = resources.files("perdpp.envs").joinpath("maps", f"{versioned}.txt").read_text(encoding="utf-8")
    return parse_map(text, source=f"envs/maps/{versioned}.txt", name=name)


def _valid_forms() -> str:
    return (
        f"a paper map ({', '.join(PAPER_MAPS)}, or versioned: {', '.join(VERSIONED_PAPER_MAPS)}), "
        f"a family member <family>@<seed> with family one of {', '.join(FAMILIES)}, "
        f"a paper family member <family>@<k> with family one of {', '.join(PAPER_FAMILIES)}, "
        "or a path to a map file"
    )


def load_map(spec: str | os.PathLike[str]) -> MazeMap:
    """Load a map by paper name, ``family@seed``, or file path.

    Raises:
        ValueError: an unknown name (the message lists the valid names and
            forms), an unreadable file, or a bad map (see :func:`envs.parse_map`).
    """
    if isinstance(spec, MazeMap):
        return spec
    text_spec = os.fspath(spec)
    if not isinstance(spec, os.PathLike):
        if text_spec in PAPER_MAPS or text_spec in VERSIONED_PAPER_MAPS:
            return _paper_map(text_spec)
        family_name, at, seed_text = text_spec.partition("@")
        if at and not Path(text_spec).exists():
            if family_name in PAPER_FAMILIES:
                if not seed_text.isdigit():
                    raise ValueError(
                        f"bad member index {seed_text!r} in {text_spec!r}: expected a non-negative integer"
                    )
                return PAPER_FAMILIES[family_name].member(int(seed_text))
            if family_name not in FAMILIES:
                raise ValueError(f"unknown map family {family_name!r} in {text_spec!r}; expected {_valid_forms()}")
            if not seed_text.isdigit():
                raise ValueError(f"bad seed {seed_text!r} in {text_spec!r}: expected a non-negative integer")
            return FAMILIES[family_name].member(int(seed_text))
    path = Path(text_spec)
    if not path.exists():
        raise ValueError(f"unknown map {text_spec!r} (no such file); expected {_valid_forms()}")
    if not path.is_file():
        raise ValueError(f"{text_spec}: not a file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{text_spec}: cannot read map file ({exc.__class__.__name__}: {exc})") from None
    return parse_map(text, source=text_spec, name=path.stem)
