"""perdpp import: rebuild a results store from the JSON lines of ``perdpp export --jsonl``.

The store is a local file; the exported lines are what travels (commit them
beside a page, copy them to another machine). Importing them there makes their
cells done, so ``perdpp bench`` with the same grid runs only what is left, and
``perdpp leaderboard`` and ``perdpp export`` give what they gave from the
store that was exported.

Every line of every file is checked before the store is touched: JSON, the line
layout and its fields, a results revision this code knows (an older one is
accepted, as the store keeps older revisions' runs: ``perdpp bench`` runs
those cells again at this code's revision), a cell key that matches its config
hash, seed and revision, and a map that still reads as the map the cell was
trained on (the digest ``perdpp bench`` compares before it reuses a cell). The
first problem is one line naming ``file:line`` and exit code 2, with the store
as it was. Files of every line format are read (``JSONL_FORMATS``: formats 3 and 2's
``.jsonl.xz``, the older format 1's ``.jsonl.gz``, or any uncompressed), and every curve goes
into the store in an archive's precision (:mod:`perdpp.bench.archive`). Then all
files go in one transaction: every cell or none. A folder stands for its pieces
(``perdpp export --jsonl FOLDER/`` writes them; see :mod:`perdpp.bench.archive`), read
in name order; an experiment that several files hold takes the last file's row.

A cell already done in the store with the same content (config, map digest,
result, run provenance) is skipped and counted as present, so importing twice
changes nothing. One done with other content is a conflict: one line and exit
code 2, nothing imported, unless ``--replace``, which supersedes the stored run
with the imported one (as ``perdpp bench --fresh`` supersedes a run; the
superseded run stays in the store). Experiments missing from the store are
created from the file; one already there keeps its own description and spec.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from perdpp.bench import revision as _revision
from perdpp.bench.archive import (
    JSONL_ENDINGS,
    JSONL_FORMATS,
    ArchiveFileError,
    expand,
    lines,
    round_curve,
    unpack_curve,
)
from perdpp.bench.commands.export import EXPERIMENT_FIELDS
from perdpp.bench.errors import UserError
from perdpp.bench.store import DEFAULT_STORE, FINAL_COLUMNS, Store, cell_key

#: Fields of a cell line and the JSON types each must have (bool is not an int here).
_CELL_FIELDS: dict[str, tuple[type, ...]] = {
    "cell_key": (str,),
    "run_id": (int,),
    "config_hash": (str,),
    "seed": (int,),
    "revision": (int,),
    "agent": (str,),
    "sampler": (str,),
    "map": (str,),
    "map_digest": (str,),
    "config": (dict,),
    "result": (dict,),
    "run": (dict,),
    "claim": (dict,),
    "experiments": (list,),
}
_RUN_FIELDS: dict[str, tuple[type, ...]] = {
    "code_version": (str,),
    "git_commit": (str,),
    "git_dirty": (bool,),
    "packages": (dict,),
    "machine": (dict,),
    "worker": (str,),
    "group_seeds": (str,),
    "finished_at": (int, float),
}
_CLAIM_FIELDS: dict[str, tuple[type, ...]] = {
    "owner": (str, type(None)),
    "attempts": (int,),
    "progress": (int, float),
    "updated_at": (int, float),
}
_MEMBER_FIELDS: dict[str, tuple[type, ...]] = {"name": (str,), "label": (str,), "variant": (str,), "index": (int,)}
_EXPERIMENT_TYPES: dict[str, tuple[type, ...]] = {
    "name": (str,),
    "source": (str,),
    "description": (str,),
    "protocol": (str,),
    "spec_json": (str,),
    "created_at": (int, float),
    "updated_at": (int, float),
}
assert tuple(_EXPERIMENT_TYPES) == EXPERIMENT_FIELDS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "import",
        help="rebuild a results store from perdpp export --jsonl files",
        description=__doc__.splitlines()[0].replace("``", ""),
    )
    p.add_argument(
        "files",
        nargs="+",
        metavar="FILE",
        help=f"files written by perdpp export --jsonl ({', '.join(JSONL_ENDINGS)}), or folders of "
        "its pieces (every piece, in name order)",
    )
    p.add_argument(
        "--store",
        default=DEFAULT_STORE,
        metavar="FILE",
        help=f"results store to add the cells to (default {DEFAULT_STORE}; created if missing)",
    )
    p.add_argument(
        "--replace",
        action="store_true",
        help="a cell done in the store with other results takes the imported run (the stored one is "
        "kept, superseded); without it such a cell stops the import",
    )
    p.add_argument("--json", action="store_true", help="print the counts as one JSON object")
    p.set_defaults(func=handle)


#: The final metrics a result must hold as finite numbers where it holds them (a NaN would rank on every page).
FINAL_METRICS = (*FINAL_COLUMNS, "final_joint_success", "final_return")


#: A line (or file) that cannot be imported: ``file:line: what is wrong``.
ImportFileError = ArchiveFileError


def _check_fields(where: str, what: str, obj: Mapping[str, Any], fields: Mapping[str, tuple[type, ...]]) -> None:
    for name, types in fields.items():
        if name not in obj:
            raise ImportFileError(f"{where}: {what} has no field {name!r}")
        value = obj[name]
        if isinstance(value, bool) and bool not in types:
            ok = False
        else:
            ok = isinstance(value, types)
        if not ok:
            want = " or ".join("null" if t is type(None) else t.__name__ for t in types)
            raise ImportFileError(f"{where}: {what} field {name!r} is {json.dumps(value)[:40]}, not {want}")


def _check_cell(where: str, c: Mapping[str, Any]) -> None:
    _check_fields(where, "cell", c, _CELL_FIELDS)
    _check_fields(where, "cell run", c["run"], _RUN_FIELDS)
    _check_fields(where, "cell claim", c["claim"], _CLAIM_FIELDS)
    rev = c["revision"]
    if rev not in _revision.CHANGELOG:
        raise ImportFileError(
            f"{where}: results revision {rev} is unknown to this perdpp (it knows "
            f"1-{_revision.RESULTS_REVISION}); import with the code that wrote it, or newer"
        )
    want = cell_key(c["config_hash"], c["seed"], rev)
    if c["cell_key"] != want:
        raise ImportFileError(
            f"{where}: cell key {c['cell_key']!r} does not match its config hash, seed and "
            f"revision (they make {want!r})"
        )
    result = c["result"]
    for field, value in (("seed", c["seed"]), ("map_digest", c["map_digest"])):
        if field in result and result[field] != value:
            raise ImportFileError(f"{where}: result {field} {result[field]!r} is not the cell's {value!r}")
    if c["config"].get("env.map", c["map"]) != c["map"]:
        raise ImportFileError(f"{where}: config env.map {c['config']['env.map']!r} is not the cell's map {c['map']!r}")
    for name in FINAL_METRICS:
        value = result.get(name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ImportFileError(f"{where}: result {name} is {value}, not a finite number")
    curve = result.get("curve", [])
    if not isinstance(curve, list) or not all(isinstance(ep, dict) for ep in curve):
        raise ImportFileError(f"{where}: result curve is not a list of epoch objects")
    for ep in curve:
        if "epoch" in ep and (isinstance(ep["epoch"], bool) or not isinstance(ep["epoch"], int)):
            raise ImportFileError(f"{where}: result curve epoch {json.dumps(ep['epoch'])[:40]} is not a whole number")
    for m in c["experiments"]:
        if not isinstance(m, dict):
            raise ImportFileError(f"{where}: an experiments entry is not an object")
        _check_fields(where, "experiments entry", m, _MEMBER_FIELDS)


def read_file(path: Path) -> tuple[list[dict[str, Any]], list[tuple[str, dict[str, Any]]]]:
    """The experiment rows and (``file:line``, cell) pairs of one export, every line checked
    (the map digests aside: :func:`check_maps`); raises :class:`ImportFileError`."""
    experiments: list[dict[str, Any]] = []
    names: set[str] = set()
    cells: list[tuple[str, dict[str, Any]]] = []
    for n, text in lines(path):
        where = f"{path}:{n}"
        if not text.strip():
            raise ImportFileError(f"{where}: empty line (each line is one JSON object)")
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ImportFileError(f"{where}: not JSON ({exc.msg} at column {exc.colno})") from None
        if not isinstance(obj, dict):
            raise ImportFileError(f"{where}: a line is one JSON object, this one is a {type(obj).__name__}")
        if obj.get("format") not in JSONL_FORMATS or isinstance(obj.get("format"), bool):
            raise ImportFileError(
                f"{where}: line format {obj.get('format')!r} is not one this perdpp reads "
                f"({', '.join(map(str, JSONL_FORMATS))}); export it with perdpp export --jsonl"
            )
        kind = obj.get("kind")
        if kind == "experiment":
            _check_fields(where, "experiment", obj, _EXPERIMENT_TYPES)
            try:
                json.loads(obj["spec_json"])
            except json.JSONDecodeError:
                raise ImportFileError(f"{where}: experiment spec_json is not JSON") from None
            if cells:
                raise ImportFileError(f"{where}: experiment line after cell lines (experiments come first)")
            experiments.append({k: obj[k] for k in EXPERIMENT_FIELDS})
            names.add(obj["name"])
        elif kind == "cell":
            result = obj.get("result")
            if isinstance(result, dict) and "curve" in result:
                try:
                    obj["result"] = {**result, "curve": round_curve(unpack_curve(result["curve"]))}
                except ValueError as exc:
                    raise ImportFileError(f"{where}: {exc}") from None
            _check_cell(where, obj)
            for m in obj["experiments"]:
                if m["name"] not in names:
                    raise ImportFileError(
                        f"{where}: cell names experiment {m['name']!r}, which has no line in this file before it"
                    )
            cells.append((where, {k: obj[k] for k in _CELL_FIELDS}))
        else:
            raise ImportFileError(f"{where}: kind {kind!r} is not 'experiment' or 'cell'")
    return experiments, cells


def check_maps(cells: list[tuple[str, dict[str, Any]]]) -> None:
    """Each cell's map reads as the map it was trained on: the check ``perdpp bench`` makes
    before it reuses a done cell (a cell that fails it would be trained again)."""
    from perdpp.agents.config import config_hash, from_flat
    from perdpp.bench.grid import task_map

    digests: dict[str, str] = {}
    for where, c in cells:
        try:
            cfg = from_flat(c["config"])
        except (ValueError, TypeError) as exc:
            raise ImportFileError(
                f"{where}: this perdpp cannot read the cell's config ({str(exc).splitlines()[0]})"
            ) from None
        if config_hash(cfg) != c["config_hash"]:
            raise ImportFileError(
                f"{where}: config_hash {c['config_hash'][:12]} is not the hash of the cell's config "
                f"({config_hash(cfg)[:12]}): the line was edited or damaged; export it again"
            )
        task = json.dumps([c["map"], cfg.env.kind, cfg.env.agents, cfg.env.placement_seed])
        if task not in digests:
            try:
                digests[task] = str(task_map(cfg).digest())
            except (ValueError, OSError) as exc:
                raise ImportFileError(
                    f"{where}: map {c['map']!r} cannot be read here ({str(exc).splitlines()[0]})"
                ) from None
        if digests[task] != c["map_digest"]:
            raise ImportFileError(
                f"{where}: cell {c['cell_key']} was trained on map {c['map']!r} with digest {c['map_digest'][:12]}, "
                f"but that map reads as {digests[task][:12]} here (its file changed; perdpp bench would train the "
                f"cell again): restore the map or leave this file out"
            )


def handle(args: argparse.Namespace) -> int:
    experiments: list[dict[str, Any]] = []
    cells: list[tuple[str, dict[str, Any]]] = []
    files = expand(args.files)
    for f in files:
        exps, got = read_file(f)
        experiments += exps
        cells += got
    # An experiment in several files (the pieces of a folder) takes the row of the last: the newest piece.
    experiments = list({e["name"]: e for e in experiments}.values())
    check_maps(cells)
    path = Path(args.store)
    made = not path.exists()
    try:
        with Store(path) as store:
            counts = store.import_cells(experiments, cells, replace=args.replace)
    except UserError:
        if made:  # a store this import created and then put nothing in: leave no empty file behind
            for leftover in (path, Path(f"{path}-wal"), Path(f"{path}-shm")):
                try:
                    leftover.unlink(missing_ok=True)
                except OSError:
                    pass  # never made (a path under a file): nothing to remove
        raise
    older = sum(1 for _, c in cells if c["revision"] < _revision.RESULTS_REVISION)
    report = {**counts, "cells": len(cells), "older_revision": older, "files": len(files), "store": args.store}
    if args.json:
        print(json.dumps(report))
        return 0
    line = (
        f"perdpp import: {counts['imported']} cells imported, {counts['present']} already present"
        + (f", {counts['replaced']} replaced" if args.replace else "")
        + f", from {len(files)} file{'s' if len(files) != 1 else ''} into {args.store}"
    )
    if older:
        line += (
            f" ({older} of an older results revision than this code's {_revision.RESULTS_REVISION}: "
            f"perdpp bench runs those cells again)"
        )
    print(line)
    return 0
