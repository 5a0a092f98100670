"""Benchmark grids: from flags, a TOML experiment file or a preset to a list of cells.

A *cell* is one seed of one configuration; its key is ``<config hash>:<seed>``
(the hash excludes the seed, so all seeds of a configuration share it). Cells
with the same hash form a *group* that a worker trains in lockstep
(``agents.train(cfg, seeds)``) and commits seed by seed.

An experiment spec (TOML file, preset, or flags) has these fields::

    name = "paper"                      # experiment name in the store
    description = "one paragraph"
    protocol = "what the run measures"  # shown in the leaderboard header
    runs = ["dqn:uniform", "pded"]      # explicit agent[:sampler] pairs, each with
                                        #   optional KEY=VALUE overrides of its own
                                        #   ("nstep:uniform agent.n_step=2"), or:
    agents = ["dqn", "elastic"]         #   agents x samplers (default: each
    samplers = ["uniform", "per"]       #   agent's default sampler)
    maps = ["map1", "sparse16@0-4"]     # <family>@a-b expands to members a..b
    seeds = "0-9"                       # as agents.seeds.parse_seeds reads it
    eval_maps = ["sparse16@10000-10004"]  # held-out maps for greedy evaluation
    group_size = 0                      # max seeds per lockstep group (0: all)
    [set]                               # config overrides for every cell
    "train.epochs" = 100
    [sweep]                             # crossed with everything else
    "elastic.rule" = ["table", "section"]
    [by_map."Acrobot-v1"]               # overrides for one map's cells only (after
    "agent.lr" = 6.3e-4                 #   [set], before a run's own): a protocol whose
                                        #   settings differ per task

Nested TOML tables under ``set``/``sweep`` flatten to dotted keys, so
``[set.train] epochs = 5`` equals ``"train.epochs" = 5``.
"""

from __future__ import annotations

import itertools
import math
import re
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from perdpp.bench.store import cell_key

SPEC_FIELDS = (
    "name",
    "description",
    "protocol",
    "runs",
    "agents",
    "samplers",
    "maps",
    "seeds",
    "eval_maps",
    "group_size",
    "set",
    "sweep",
    "by_map",
    "page",
)
_MAP_RANGE = re.compile(r"^(?P<family>[A-Za-z][\w-]*)@(?P<lo>\d+)-(?P<hi>\d+)$")


class GridError(ValueError):
    """A mistake in a grid spec (unknown name, bad value, bad TOML); one line."""


@dataclass
class GridSpec:
    """What to cross; every field may come from TOML, a preset or a flag."""

    name: str = "adhoc"
    description: str = ""
    protocol: str = ""
    runs: list[str] = field(default_factory=list)
    agents: list[str] = field(default_factory=list)
    samplers: list[str] = field(default_factory=list)
    maps: list[str] = field(default_factory=lambda: ["map1"])
    seeds: str = "0"
    eval_maps: list[str] = field(default_factory=list)
    group_size: int = 0
    set: dict[str, Any] = field(default_factory=dict)
    sweep: dict[str, list[Any]] = field(default_factory=dict)
    #: Per map (as ``maps`` names it, or one member of an expanded family), overrides of its cells alone.
    by_map: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: The page's declared sections and comparisons (``bench.leaderboard.page_spec``), as its ``[page]`` table.
    page: dict[str, Any] = field(default_factory=dict)
    source: str = "flags"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Cell:
    """One seed of one configuration."""

    experiment: str
    agent: str
    sampler: str
    map: str
    seed: int
    variant: str
    label: str
    config: dict[str, Any]
    config_hash: str
    eval_maps: tuple[str, ...] = ()
    task_digest: str = ""  # the map's (and placed agents') digest when the grid was planned

    @property
    def key(self) -> str:
        """The store's cell key: config hash and seed at this code's results revision."""
        return cell_key(self.config_hash, self.seed)

    def line(self) -> str:
        """One line for ``--dry-run``."""
        var = f" [{self.variant}]" if self.variant else ""
        return f"{self.experiment}  {self.label:<18} {self.map:<14} seed={self.seed:<4} {self.config_hash[:12]}{var}"


@dataclass(frozen=True)
class Group:
    """The cells of one configuration, trained together in lockstep."""

    config_hash: str
    cells: tuple[Cell, ...]

    @property
    def seeds(self) -> list[int]:
        return [c.seed for c in self.cells]

    @property
    def first(self) -> Cell:
        return self.cells[0]


@dataclass(frozen=True)
class Experiment:
    """An expanded, validated grid."""

    spec: GridSpec
    cells: tuple[Cell, ...]

    @property
    def name(self) -> str:
        return self.spec.name

    def groups(self) -> list[Group]:
        """Cells grouped by config hash, in grid order, split to ``group_size``."""
        by_hash: dict[str, list[Cell]] = {}
        for c in self.cells:
            by_hash.setdefault(c.config_hash, []).append(c)
        size = self.spec.group_size
        out = []
        for h, cells in by_hash.items():
            step = size if size > 0 else len(cells)
            for i in range(0, len(cells), step):
                out.append(Group(h, tuple(cells[i : i + step])))
        return out


# -- reading specs -------------------------------------------------------------


def preset_names() -> list[str]:
    """The shipped presets (``bench/presets/*.toml``)."""
    return sorted(p.name[: -len(".toml")] for p in _preset_dir().iterdir() if p.name.endswith(".toml"))


def _preset_dir() -> Any:
    """The presets folder (package data of ``bench``, so it ships in wheels)."""
    return resources.files("perdpp.bench") / "presets"


def load_preset(name: str) -> GridSpec:
    """The spec of a shipped preset; unknown names list the valid ones."""
    names = preset_names()
    if name not in names:
        raise GridError(f"unknown preset {name!r} (valid: {', '.join(names)})")
    res = _preset_dir() / f"{name}.toml"
    return parse_toml(res.read_text(encoding="utf-8"), f"preset {name}", default_name=name)


def preset_page(name: str) -> dict[str, Any] | None:
    """The ``[page]`` table of the shipped preset ``name`` (None: no such preset, or it declares none)."""
    try:
        return load_preset(name).page or None
    except GridError:
        return None


def load_file(path: str | Path) -> GridSpec:
    """The spec in a TOML experiment file; errors name the file (and line)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise GridError(f"{p}: cannot read experiment file ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise GridError(
            f"{p}: not a TOML experiment file (not UTF-8 text: byte {exc.start} is 0x{exc.object[exc.start]:02x})"
        ) from None
    return parse_toml(text, str(p), default_name=p.stem)


def parse_toml(text: str, origin: str, *, default_name: str = "adhoc") -> GridSpec:
    """Parse an experiment spec from TOML text; ``origin`` names it in errors."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # The decoder's message ends with "(at line L, column C)".
        raise GridError(f"{origin}: invalid TOML: {exc}") from None
    return spec_from_mapping(data, origin, default_name=default_name)


def spec_from_mapping(data: Mapping[str, Any], origin: str, *, default_name: str = "adhoc") -> GridSpec:
    """Build a spec from a decoded mapping, checking every field's type."""
    unknown = sorted(set(data) - set(SPEC_FIELDS))
    if unknown:
        raise GridError(f"{origin}: unknown field {unknown[0]!r} (valid: {', '.join(SPEC_FIELDS)})")
    spec = GridSpec(name=default_name, source=origin)
    for key in ("name", "description", "protocol"):
        if key in data:
            setattr(spec, key, _want_str(data[key], origin, key))
    for key in ("runs", "agents", "samplers", "maps", "eval_maps"):
        if key in data:
            setattr(spec, key, _want_str_list(data[key], origin, key))
    if "seeds" in data:
        seeds = data["seeds"]
        if isinstance(seeds, list) and all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
            seeds = ",".join(str(s) for s in seeds)
        spec.seeds = _want_str(seeds, origin, "seeds")
    if "group_size" in data:
        gs = data["group_size"]
        if not isinstance(gs, int) or isinstance(gs, bool) or gs < 0:
            raise GridError(f"{origin}: group_size must be an integer >= 0, got {gs!r}")
        spec.group_size = gs
    if "set" in data:
        spec.set = _flatten(_want_table(data["set"], origin, "set"))
    if "sweep" in data:
        sweep = _flatten(_want_table(data["sweep"], origin, "sweep"))
        for k, v in sweep.items():
            if not isinstance(v, list) or not v:
                raise GridError(f"{origin}: sweep.{k} must be a non-empty list of values")
        spec.sweep = sweep
    if "by_map" in data:
        by_map = _want_table(data["by_map"], origin, "by_map")
        spec.by_map = {str(m): _flatten(_want_table(t, origin, f"by_map.{m}")) for m, t in by_map.items()}
    if "page" in data:
        spec.page = _page(data["page"], origin)
    return spec


def _page(table: Any, origin: str) -> dict[str, Any]:
    """A ``[page]`` table checked (``bench.leaderboard.page_spec``), as its normal form."""
    from perdpp.bench.leaderboard.page_spec import PageSpecError, from_mapping

    try:
        return from_mapping(table, origin).to_dict()
    except PageSpecError as exc:
        raise GridError(str(exc)) from None


def _want_str(v: Any, origin: str, key: str) -> str:
    if not isinstance(v, str):
        raise GridError(f"{origin}: {key} must be a string, got {v!r}")
    return v


def _want_str_list(v: Any, origin: str, key: str) -> list[str]:
    if isinstance(v, str):
        v = split_list(v, f"{origin}: {key}")
    if not isinstance(v, list) or not all(isinstance(x, str) and x.strip() for x in v):
        raise GridError(f"{origin}: {key} must be a list of names, got {v!r}")
    return [x.strip() for x in v]


def _want_table(v: Any, origin: str, key: str) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise GridError(f"{origin}: {key} must be a table of dotted keys")
    return v


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def split_list(text: str, what: str = "list") -> list[str]:
    """A comma-separated command-line list (``GridError`` for an empty entry, ``a,,b`` or a trailing comma:
    a name left out by mistake); an all-blank text is the empty list."""
    if not text.strip():
        return []
    parts = [p.strip() for p in text.split(",")]
    if not all(parts):
        raise GridError(f"{what} {text!r}: an empty entry (give names separated by single commas)")
    return parts


def parse_set(items: Iterable[str]) -> dict[str, str]:
    """``--set key=value`` items into a dict (values stay strings: the config parses them)."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise GridError(f"--set {item!r}: expected KEY=VALUE, e.g. --set train.epochs=5")
        out[key.strip()] = value.strip()
    return out


# -- expansion -----------------------------------------------------------------


def expand_maps(specs: Sequence[str]) -> list[str]:
    """Map specs with ``<family>@a-b`` ranges expanded to members; order kept."""
    from perdpp.bench.limits import MAX_MAPS

    out: list[str] = []
    count = 0
    for s in specs:
        m = _MAP_RANGE.match(s)
        if m:
            lo, hi = int(m["lo"]), int(m["hi"])
            if hi < lo:
                raise GridError(f"map {s!r}: range end is below its start")
            count += hi - lo + 1
        else:
            count += 1
        if count > MAX_MAPS:
            raise GridError(f"maps: {s!r} makes more than {MAX_MAPS} maps in one grid (at most {MAX_MAPS})")
        if m:
            out.extend(f"{m['family']}@{i}" for i in range(lo, hi + 1))
        else:
            out.append(s)
    return list(dict.fromkeys(out))


def task_map(cfg: Any) -> Any:
    """The map a cell's configuration trains on, as its file reads now.

    The task kind's map (``agents.tasks``): a single-agent cell's :class:`envs.MazeMap`, a
    multi-agent cell's :class:`envs.multi.MultiMap` with its agents placed. Raises
    ``ValueError``/``OSError`` for a bad map or agent count.
    """
    from perdpp.agents.tasks import task_kind

    return task_kind(cfg).load_map(cfg)


def _map_digest(name: str, what: str, load: Callable[[], Any], multi: bool) -> str:
    """``load().digest()``, with a one-line :class:`GridError` naming the map when it fails."""
    try:
        return str(load().digest())
    except (ValueError, OSError) as exc:
        from perdpp.envs.multi import MULTI_MAPS

        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        from perdpp.envs.gym_spec import is_gym_id

        if not multi and name in MULTI_MAPS:
            msg += " (a multi-agent map: set env.kind=multi)"
        elif is_gym_id(name) and "Gymnasium" not in msg:
            msg += " (a Gymnasium id: set env.kind=gym)"
        # envs' messages usually name the map already; do not say it twice.
        raise GridError(msg if repr(name) in msg else f"{what} {name!r}: {msg}") from None


def _pairs(spec: GridSpec) -> list[tuple[str, str | None, dict[str, str]]]:
    """(agent, sampler or None for the default, the run's own overrides) in grid order."""
    from perdpp import agents

    valid_agents = agents.available()
    from perdpp.samplers import available as sampler_names

    valid_samplers = sampler_names()
    if spec.runs and (spec.agents or spec.samplers):
        raise GridError("give either runs (agent:sampler pairs) or agents/samplers, not both")
    pairs: list[tuple[str, str | None, dict[str, str]]] = []
    if spec.runs:
        for r in spec.runs:
            head, *sets = r.split()
            agent, _, sampler = head.partition(":")
            try:
                own = parse_set(sets)
            except GridError:
                raise GridError(
                    f"run {r!r}: after agent[:sampler], give KEY=VALUE overrides, e.g. 'nstep:uniform agent.n_step=2'"
                ) from None
            if "env.map" in own:
                raise GridError(f"run {r!r}: give maps with maps = [...], not env.map")
            pairs.append((agent.strip(), sampler.strip() or None, own))
    else:
        agent_list = spec.agents or ["dqn"]
        sampler_list: list[str | None] = list(spec.samplers) or [None]
        pairs = [(a, s, {}) for a in agent_list for s in sampler_list]
    for a, s, _ in pairs:
        if a not in valid_agents:
            raise GridError(f"unknown agent {a!r} (valid: {', '.join(valid_agents)})")
        if s is not None and s not in valid_samplers:
            raise GridError(f"unknown sampler {s!r} (valid: {', '.join(valid_samplers)})")
    return pairs


def variants(sweep: Mapping[str, list[Any]]) -> list[tuple[str, dict[str, Any]]]:
    """The cross product of sweep values as (name, overrides); the name is the cell's variant."""
    from perdpp.bench.limits import MAX_VARIANTS

    if not sweep:
        return [("", {})]
    keys = list(sweep)
    n = math.prod(len(sweep[k]) for k in keys)
    if n > MAX_VARIANTS:
        raise GridError(f"sweep: {n} variants (the product of {len(keys)} value lists); at most {MAX_VARIANTS}")
    out = []
    for values in itertools.product(*(sweep[k] for k in keys)):
        ov = dict(zip(keys, values))
        out.append((",".join(f"{k}={_fmt(v)}" for k, v in ov.items()), ov))
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    return str(v)


def expand(spec: GridSpec) -> Experiment:
    """Validate a spec and cross it into cells; raises :class:`GridError`.

    Every cell's configuration is built (and so validated by the agents'
    config) here, before anything touches a store. A configuration reached
    twice (``pded`` and ``elastic:per_dpp``, or a sweep value equal to the
    default) becomes one cell, listed under its first label.
    """
    from perdpp.agents import config as agent_config
    from perdpp.agents.tasks import task_kind
    from perdpp.bench.limits import check_config, parse_seeds

    if not spec.name or not re.match(r"^[\w.@+-]+$", spec.name):
        raise GridError(f"experiment name {spec.name!r}: use letters, digits and . _ - + @")
    try:
        seeds = parse_seeds(spec.seeds)
    except ValueError as exc:
        raise GridError(str(exc)) from None
    pairs = _pairs(spec)
    maps = expand_maps(spec.maps)
    if not maps:
        raise GridError("no maps given")
    eval_maps = tuple(expand_maps(spec.eval_maps))
    from perdpp import envs

    for em in eval_maps:
        _map_digest(em, "eval map", lambda: envs.load_map(em), multi=False)
    digests: dict[tuple[Any, ...], str] = {}  # one load per distinct task
    if "env.map" in spec.set or "env.map" in spec.sweep:
        raise GridError("config key env.map: give maps with --maps (or maps = [...] in the file), not --set")
    for mp, own_set in spec.by_map.items():
        if mp not in maps:
            raise GridError(f"by_map.{mp}: not one of the grid's maps (valid: {', '.join(maps)})")
        if "env.map" in own_set:
            raise GridError(f"by_map.{mp}: env.map is the table's own name, not a key in it")
    sweep_variants = variants(spec.sweep)
    from perdpp.bench.limits import MAX_CELLS

    total = len(pairs) * len(maps) * len(sweep_variants) * len(seeds)
    if total > MAX_CELLS:
        raise GridError(
            f"the grid has {total} cells ({len(pairs)} runs x {len(maps)} maps x {len(sweep_variants)} variants x "
            f"{len(seeds)} seeds); at most {MAX_CELLS}"
        )
    cells: list[Cell] = []
    seen: set[str] = set()
    for (agent, sampler, own), mp, (vname, vset) in itertools.product(pairs, maps, sweep_variants):
        overrides = {**spec.set, **spec.by_map.get(mp, {}), **own, **vset, "env.map": mp}
        vname = ",".join([*(f"{k}={v}" for k, v in own.items()), *([vname] if vname else [])])
        try:
            cfg = agent_config.build(agent, sampler, overrides)
            check_config(cfg, group=min(spec.group_size or len(seeds), len(seeds)))
        except ValueError as exc:
            raise GridError(str(exc).splitlines()[0]) from None
        h = agent_config.config_hash(cfg)
        flat = cfg.flat()
        task = (mp, cfg.env.kind, cfg.env.agents, cfg.env.placement_seed)
        if task not in digests:
            digests[task] = _map_digest(mp, "map", lambda: task_map(cfg), multi=cfg.env.kind == "multi")
            if "@" not in mp:  # two names of one map (map1 and map1-v1) would run it twice as two "maps"
                same = [t[0] for t, d in digests.items() if d == digests[task] and t[1:] == task[1:] and t != task]
                if same:
                    raise GridError(
                        f"maps {same[0]!r} and {mp!r} are the same map (digest {digests[task][:12]}): give it once"
                    )
        if eval_maps and not task_kind(cfg).heldout_eval:
            raise GridError(f"eval_maps: held-out evaluation is single-agent only (not with env.kind={cfg.env.kind})")
        label = cfg.label if cfg.label == "pded" else f"{cfg.label}+{agent_config.sampler_label(flat)}"
        for seed in seeds:
            cell = Cell(
                spec.name, agent, str(flat["sampler.name"]), mp, seed, vname, label, flat, h, eval_maps, digests[task]
            )
            if cell.key in seen:
                continue
            seen.add(cell.key)
            cells.append(cell)
    return Experiment(spec, tuple(cells))


def merge_flags(
    base: GridSpec,
    *,
    name: str | None = None,
    runs: str | None = None,
    agents: str | None = None,
    samplers: str | None = None,
    maps: str | None = None,
    seeds: str | None = None,
    sets: Sequence[str] = (),
    page_sections: str | None = None,
    primary: str | None = None,
    second: str | None = None,
) -> GridSpec:
    """Command-line flags on top of a preset/file spec (flags win; --set adds).

    ``page_sections`` (``a,b``), ``primary`` (``X,Y``: two samplers) and ``second`` (``A,B``: two
    ``step:sampler`` combinations) set those fields of the page's ``[page]`` table.
    """
    spec = replace(base, set=dict(base.set), sweep=dict(base.sweep), page=dict(base.page))
    page = dict(spec.page)
    if page_sections is not None:
        page["sections"] = split_list(page_sections, "--page-sections")
    for key, value in (("primary", primary), ("second", second)):
        if value is not None:
            parts = split_list(value)
            if len(parts) != 2:
                raise GridError(f"--{key} {value!r}: give two names, X,Y")
            page[key] = {"x": parts[0], "y": parts[1]}
    if page != spec.page:
        spec.page = _page(page, "flags")
    if name is not None:
        spec.name = name
    if runs is not None:
        spec.runs, spec.agents, spec.samplers = split_list(runs, "--runs"), [], []
    if agents is not None or samplers is not None:
        if agents is None and spec.runs:
            # --samplers on a spec of pairs: cross those pairs' agents instead.
            spec.agents = list(dict.fromkeys(r.partition(":")[0].strip() for r in spec.runs))
        spec.runs = []
        if agents is not None:
            spec.agents = split_list(agents, "--agents")
        if samplers is not None:
            spec.samplers = split_list(samplers, "--samplers")
    if maps is not None:
        spec.maps = split_list(maps, "--maps")
    if seeds is not None:
        spec.seeds = seeds
    spec.set.update(parse_set(sets))
    return spec
