"""perdpp export: the results store as CSV files, for pandas and spreadsheets, as rliable scores, or as JSON lines.

--csv DIR writes every store table as <table>.csv and two joined, analysis-ready
tables: results.csv (one row per experiment cell with a finished run: its
labels, config hash, commit and final metrics) and curves.csv (one row per
epoch of those runs).

The CSV files are written into a temporary folder beside --csv and moved into place
only when all of them are complete, so a fault half-way (a damaged store, a full disk)
leaves no partial CSV and an earlier export as it was.

--rliable FILE writes one experiment's scores in the shape the rliable library
takes: {"scores": {algorithm: runs x tasks}, "tasks": [...], "metric": ...} as
JSON, where an algorithm is a grid row (label and variant), a task a map and a
run a seed. Load it with
``scores = {k: np.array(v) for k, v in json.load(open(FILE))["scores"].items()}``.

--jsonl FILE.jsonl.xz writes the finished cells themselves, everything the store
holds for them, as xz-compressed JSON lines that ``perdpp import`` turns back
into a store: first one line per experiment (``"kind": "experiment"``: its name,
source, description, protocol, spec and times), then one line per done cell
(``"kind": "cell"``): its key, the id of its run in the store, config hash, seed, results revision, agent, sampler,
map and map digest, the flat ``config``, the whole ``result`` (every final metric,
the per-epoch ``curve`` as columns, the timings), ``run`` (code version, commit, packages,
machine, worker, group seeds, finish time), ``claim`` (the cell row's owner,
attempts, progress and time) and ``experiments`` (each membership's label, variant
and place among that experiment's done cells). Runs superseded by ``--fresh`` and
cells not yet done are not written. The bytes depend on the store's content only
(sorted keys, the store's order, no time stamp), so the same store exports to the
same file, and so does a store rebuilt from that file.

Line format 3 (this one): a curve whose epochs all have the same keys is written as
``{"epochs": n, "columns": {key: [value of epoch 1, ...]}}`` (else as its list of
epoch objects), its diagnostics and timings (``perdpp.bench.archive.ROUNDED_COLUMNS``) to
four significant digits and every metric exactly, and the file is xz-compressed. Format 2 is
format 3 with every value in full, format 1 gzip with one object per epoch; ``perdpp import``
reads both.

--jsonl FOLDER/ (a name ending in a slash, or a folder that exists) writes the folder's next
piece, ``NNN.jsonl.xz`` after its highest-numbered one, with the done cells that none of its
pieces holds and the experiment lines; ``perdpp import FOLDER/`` reads every piece. A grid run
over several sessions so adds each session's cells once. A cell a piece holds with other results
(run again with ``--fresh``, or by a bench whose store was not built from the folder) stops the
export in one line; with nothing new no piece is written.

--experiment selects (repeatable; default every experiment); with --jsonl its
cells and those experiments only.

--salvage (with --jsonl only) reads a store that is refused as damaged: the copy of the
done cells needs only the cells, runs and experiment tables (the epochs and finals rows
are derived again from each run's result when ``perdpp import`` puts the file into a new
store). Where the damage lies in those tables too, they are read row by row
(:meth:`Store.salvage_done_cells`) and one line says how many rows could not be read.
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import lzma
import os
import shutil
import socket
import sys
import tempfile
from pathlib import Path
from typing import Any

from perdpp.bench.archive import JSONL_FORMAT, JSONL_SUFFIX, content, held_cells, next_piece, pack_curve, pieces
from perdpp.bench.errors import UserError
from perdpp.bench.liveness import process_gone
from perdpp.bench.store import (
    DEFAULT_STORE,
    EPOCH_COLUMNS,
    FINAL_COLUMNS,
    Salvage,
    Store,
    StoreError,
    open_existing,
)

#: Per-epoch diagnostics of every single-agent run's curve (``agents.train``, ``agents.value_probe``,
#: the sampler diagnostics), written to curves.csv beside the paper's columns; empty for a run
#: made before they were recorded. Restated here so that export needs no torch.
DIAGNOSTIC_COLUMNS = (
    "stored",
    "cap_share",
    "loss",
    "td_mean_abs",
    "q_mean_abs",
    "q_max_abs",
    "target_gap",
    "noise_share",
    "clusters",
    "greedy_cycle",
    "batch_spread",
    "batch_logdet",
    "reuse_top1",
    "reuse_gini",
    "start_cells",
)

#: The experiment row fields a ``--jsonl`` experiment line carries.
EXPERIMENT_FIELDS = ("name", "source", "description", "protocol", "spec_json", "created_at", "updated_at")

RESULT_ID_COLUMNS = (
    "experiment",
    "label",
    "variant",
    "agent",
    "sampler",
    "map",
    "map_digest",
    "seed",
    "config_hash",
    "revision",
    "git_commit",
    "git_dirty",
    "code_version",
    "run_id",
)

#: The final metrics of a multi-agent run (joint names; empty in single-agent rows, as the
#: single-agent columns are in multi-agent rows, except the shared convergence epoch).
MULTI_FINAL_COLUMNS = (
    "final_joint_success",
    "final_agent_success",
    "final_conflicts_per_episode",
    "greedy_joint_success",
    "sum_path_length",
    "sum_turns",
    "sum_optimal_length",
    "sum_optimal_turns",
    "best_sum_path_length",
)
#: The final metrics of a Gymnasium-task run (``agents.gym_result.GymRunResult``; empty in maze rows, as the
#: maze's success columns are in these).
GYM_FINAL_COLUMNS = ("final_return", "final_episodes", "greedy_return", "best_greedy_return", "max_episode_steps")
RESULT_COLUMNS = (
    *FINAL_COLUMNS,
    *(c for c in MULTI_FINAL_COLUMNS if c not in FINAL_COLUMNS),
    "heldout_success",
    *GYM_FINAL_COLUMNS,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="write the results store as CSV, rliable scores or JSON lines",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--store", default=DEFAULT_STORE, metavar="FILE", help=f"results store (default {DEFAULT_STORE})")
    p.add_argument("--csv", metavar="DIR", help="folder for the CSV files (created)")
    p.add_argument("--rliable", metavar="FILE", help="write one experiment's scores for rliable as JSON")
    p.add_argument(
        "--jsonl",
        metavar="FILE",
        help=f"write the done cells, per-epoch curves included, as xz JSON "
        f"lines for perdpp import (name ends {JSONL_SUFFIX}); a FOLDER/ gets its next piece, with the cells "
        "its earlier pieces do not hold",
    )
    p.add_argument(
        "--experiment",
        action="append",
        default=[],
        metavar="NAME",
        help="only this experiment (repeatable; with --rliable one, needed when the store holds several)",
    )
    p.add_argument(
        "--metric",
        default=None,
        help="with --rliable: the per-run score (default final_success, final_joint_success for multi-agent "
        "runs, final_return for Gymnasium tasks)",
    )
    p.add_argument(
        "--salvage",
        action="store_true",
        help="with --jsonl: read a store refused as damaged, for perdpp import into a new store",
    )
    p.add_argument("--json", action="store_true", help="print what was written as one JSON object")
    p.set_defaults(func=handle)


def _cell(v: Any) -> Any:
    """CSV-friendly value: JSON for containers, empty for NULL."""
    if v is None:
        return ""
    if isinstance(v, (dict, list)):
        return json.dumps(v, sort_keys=True)
    return v


def _staging(out: Path) -> str:
    """The prefix of ``out``'s staging file or folder beside it: ``.NAME.PID.`` (a killed export's can be told
    from a running one's by its pid), after clearing what exports of ``out`` killed before left there."""
    for left in out.parent.glob(f".{glob.escape(out.name)}.*.*"):
        pid = left.name[len(out.name) + 2 :].split(".", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and process_gone(socket.gethostname(), int(pid)):
            if left.is_dir():
                shutil.rmtree(left, ignore_errors=True)
            else:
                left.unlink(missing_ok=True)
    return f".{out.name}.{os.getpid()}."


def export_csv(store: Store, out: Path) -> list[Path]:
    """Write every table plus ``results.csv`` and ``curves.csv`` into ``out``; returns the files.

    All or nothing: see the module docstring.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=_staging(out), dir=out.parent))
    try:
        names = [p.name for p in _write_all(store, tmp)]
        if not out.exists():
            os.rename(tmp, out)
        else:
            for name in names:  # same file system: each move is atomic
                os.replace(tmp / name, out / name)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return [out / n for n in names]


def _write_all(store: Store, out: Path) -> list[Path]:
    written = []
    for table in store.table_names():
        cols, rows = store.iter_table(table)
        path = out / f"{table}.csv"
        with open(path, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for r in rows:
                w.writerow([_cell(v) for v in r])
        written.append(path)
    res_path, cur_path = out / "results.csv", out / "curves.csv"
    curve_cols = ("epoch", *EPOCH_COLUMNS, *DIAGNOSTIC_COLUMNS)
    with (
        open(res_path, "w", newline="", encoding="utf-8") as rf,
        open(cur_path, "w", newline="", encoding="utf-8") as cf,
    ):
        rw, cw = csv.writer(rf), csv.writer(cf)
        rw.writerow([*RESULT_ID_COLUMNS, *RESULT_COLUMNS])
        cw.writerow([*RESULT_ID_COLUMNS, *curve_cols])
        for exp in store.experiments():
            for run in store.runs(exp["name"]):
                ids = [exp["name"] if c == "experiment" else _cell(run.get(c)) for c in RESULT_ID_COLUMNS]
                res = run["result"]
                rw.writerow([*ids, *[_cell(res.get(c)) for c in RESULT_COLUMNS]])
                for ep in res.get("curve") or []:
                    cw.writerow([*ids, *[_cell(ep.get(c)) for c in curve_cols]])
    written += [res_path, cur_path]
    return written


def _chosen_experiments(store: Store, names: list[str]) -> list[str] | None:
    """``names`` checked against the store (None: every experiment), one line for an unknown one."""
    if not names:
        return None
    known = [e["name"] for e in store.experiments()]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise UserError(f"--experiment {unknown[0]!r}: not in the store (it holds {', '.join(known) or 'none'})")
    return names


def jsonl_records(store: Store, experiments: list[str] | None = None) -> list[dict[str, Any]]:
    """The ``--jsonl`` lines' objects for the chosen experiments, in file order (see the module docstring)."""
    return _records(store.experiments(), store.done_cells(experiments), experiments)


def salvage_records(store: Store, experiments: list[str] | None = None) -> tuple[list[dict[str, Any]], Salvage]:
    """:func:`jsonl_records` of a damaged store, read row by row, and what could not be read."""
    done, found = store.salvage_done_cells(experiments)
    return _records(found.experiments, done, experiments), found


def _records(
    experiment_rows: list[dict[str, Any]], done: list[dict[str, Any]], experiments: list[str] | None
) -> list[dict[str, Any]]:
    chosen = set(experiments) if experiments is not None else None
    lines = []
    for e in experiment_rows:
        if chosen is None or e["name"] in chosen:
            lines.append({"kind": "experiment", "format": JSONL_FORMAT, **{k: e[k] for k in EXPERIMENT_FIELDS}})
    for cell in done:
        result = (
            {**cell["result"], "curve": pack_curve(cell["result"]["curve"])}
            if "curve" in cell["result"]
            else cell["result"]
        )
        lines.append({"kind": "cell", "format": JSONL_FORMAT, **cell, "result": result})
    return lines


def jsonl_line(record: dict[str, Any]) -> bytes:
    """One ``--jsonl`` line: compact JSON with sorted keys, newline-terminated."""
    return json.dumps(record, sort_keys=True, separators=(",", ":")).encode("utf-8") + b"\n"


def export_jsonl(
    store: Store,
    out: Path,
    experiments: list[str] | None = None,
    records: list[dict[str, Any]] | None = None,
) -> dict[str, int]:
    """Write ``out`` (xz JSON lines, written beside and moved into place whole; ``records``, or the store's
    :func:`jsonl_records`); returns line counts."""
    if not out.name.endswith(JSONL_SUFFIX):
        raise UserError(
            f"--jsonl {out}: the file name must end {JSONL_SUFFIX} (e.g. leaderboards/data/quick{JSONL_SUFFIX})"
        )
    if records is None:
        records = jsonl_records(store, experiments)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=_staging(out), dir=out.parent)
    try:
        with os.fdopen(fd, "wb") as raw, lzma.LZMAFile(raw, "wb", preset=6) as xz:
            for record in records:
                xz.write(jsonl_line(record))
        os.chmod(tmp, 0o644)  # a file to commit, not a private temporary
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    cells = sum(1 for r in records if r["kind"] == "cell")
    return {"experiments": len(records) - cells, "cells": cells}


def is_folder(target: str) -> bool:
    """Whether ``--jsonl`` names a folder of pieces: one that exists, or a name ending in a slash."""
    return target.endswith(("/", os.sep)) or Path(target).is_dir()


def export_piece(
    store: Store,
    folder: Path,
    experiments: list[str] | None = None,
    records: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Write the folder's next piece: the done cells (``records``, or the store's) that none of its pieces
    holds, with the experiment lines. A cell a piece holds with other content stops it in one line; with no new
    cell nothing is written. Returns the counts and the piece (None when nothing was written)."""
    if folder.exists() and not folder.is_dir():
        raise UserError(f"--jsonl {folder}/: {folder} is a file, not a folder of pieces")
    folder.mkdir(parents=True, exist_ok=True)
    held = held_cells(pieces(folder))
    if records is None:
        records = jsonl_records(store, experiments)
    fresh: list[dict[str, Any]] = []
    earlier = 0
    for r in records:
        if r["kind"] != "cell":
            continue
        there = held.get(r["cell_key"])
        if there is None:
            fresh.append(r)
        elif there[1] == content(r):
            earlier += 1
        else:
            raise UserError(
                f"{there[0]}: holds cell {r['cell_key']} with other results than {store.path} (the store ran it "
                f"again: --fresh, or the folder was not imported first); export into another folder, or build the "
                f"store with perdpp import {folder}/ before perdpp bench"
            )
    counts: dict[str, Any] = {"experiments": sum(1 for r in records if r["kind"] == "experiment")}
    if not fresh:
        return {**counts, "cells": 0, "earlier": earlier, "piece": None}
    piece = next_piece(folder)
    export_jsonl(store, piece, records=[r for r in records if r["kind"] == "experiment"] + fresh)
    return {**counts, "cells": len(fresh), "earlier": earlier, "piece": str(piece)}


def rliable_scores(store: Store, experiment: str | None, metric: str | None = None) -> dict[str, Any]:
    """One experiment's per-run ``metric`` as rliable's ``{algorithm: runs x tasks}`` (lists of floats).

    Runs are the seeds in grid order; every (algorithm, task) must have the same
    number of runs (rliable takes rectangular arrays), or this raises ``UserError``.
    """
    names = [e["name"] for e in store.experiments()]
    if experiment is None:
        if len(names) != 1:
            raise UserError(f"--rliable: give --experiment (the store holds {', '.join(names) or 'no experiment'})")
        experiment = names[0]
    elif experiment not in names:
        raise UserError(f"--experiment {experiment!r}: not in the store (it holds {', '.join(names) or 'none'})")
    cells: dict[str, dict[str, list[float]]] = {}
    tasks: list[str] = []
    for run in store.runs(experiment):
        if metric is None:  # the task kind's primary metric (agents load torch: only when asked)
            from perdpp.agents.tasks import TASK_KINDS

            metric = TASK_KINDS[str(run["config"].get("env.kind", "single"))].primary_metric
        if metric not in run["result"]:
            raise UserError(
                f"--metric {metric!r}: not a result field of {run['label']} "
                f"(try one of {', '.join(c for c in RESULT_COLUMNS if c in run['result'])})"
            )
        alg = run["label"] + (f" [{run['variant']}]" if run.get("variant") else "")
        if run["map"] not in tasks:
            tasks.append(run["map"])
        value = run["result"][metric]
        cells.setdefault(alg, {}).setdefault(run["map"], []).append(float("nan") if value is None else float(value))
    if not cells:
        raise UserError(f"--rliable: experiment {experiment!r} has no finished runs yet")
    scores: dict[str, list[list[float]]] = {}
    for alg, by_task in cells.items():
        counts = {t: len(by_task.get(t, [])) for t in tasks}
        if len(set(counts.values())) != 1:
            raise UserError(
                f"--rliable: {alg} has unequal runs per map ({counts}); rliable needs a full grid "
                f"(finish it with perdpp bench)"
            )
        n = counts[tasks[0]]
        scores[alg] = [[by_task[t][i] for t in tasks] for i in range(n)]
    return {"experiment": experiment, "metric": metric, "tasks": tasks, "scores": scores}


def handle(args: argparse.Namespace) -> int:
    if not args.csv and not args.rliable and not args.jsonl:
        raise UserError(f"export: give --csv DIR, --rliable FILE and/or --jsonl FILE{JSONL_SUFFIX}")
    if args.rliable and len(args.experiment) > 1:
        raise UserError("--rliable: give one --experiment (the scores are one experiment's)")
    if args.salvage and (args.csv or args.rliable or not args.jsonl):
        raise UserError(
            f"--salvage: give --jsonl FILE{JSONL_SUFFIX} only (the done cells that can be read, for perdpp import)"
        )
    store = open_existing(args.store, check=not args.salvage)
    report: dict[str, Any] = {}
    try:
        if args.jsonl:
            try:
                chosen = _chosen_experiments(store, args.experiment)
                records, found = salvage_records(store, chosen) if args.salvage else (None, None)
                if is_folder(args.jsonl):
                    counts = export_piece(store, Path(args.jsonl), chosen, records)
                else:
                    counts = export_jsonl(store, Path(args.jsonl), chosen, records)
                if found is not None:
                    print(f"perdpp export: --salvage: {found.line(counts['cells'])}", file=sys.stderr)
            except OSError as exc:
                raise UserError(f"{args.jsonl}: cannot write ({exc.strerror})") from None
            except StoreError as exc:
                if not args.salvage:
                    raise
                raise UserError(
                    f"{args.store}: --salvage: the damage lies in the cells or runs themselves "
                    f"({str(exc).partition('(')[2].partition(')')[0]}); restore from an earlier perdpp export "
                    f"--jsonl file with perdpp import"
                ) from None
            report["jsonl"] = {"file": args.jsonl, **counts}
        if args.rliable:
            payload = rliable_scores(store, args.experiment[0] if args.experiment else None, args.metric)
            left = next((st for st in store.status() if st.name == payload["experiment"]), None)
            if left is not None and left.done < left.total:
                print(
                    f"perdpp export: --rliable: {payload['experiment']} has {left.done} of {left.total} cells done; "
                    "the scores hold the finished runs only (an algorithm with none is absent)",
                    file=sys.stderr,
                )
            try:
                Path(args.rliable).write_text(json.dumps(payload) + "\n", encoding="utf-8")
            except OSError as exc:
                raise UserError(f"{args.rliable}: cannot write ({exc.strerror})") from None
            report["rliable"] = {
                "file": args.rliable,
                "experiment": payload["experiment"],
                "algorithms": sorted(payload["scores"]),
                "tasks": payload["tasks"],
            }
        if args.csv:
            try:
                files = export_csv(store, Path(args.csv))
            except OSError as exc:
                raise UserError(f"{args.csv}: cannot write ({exc.strerror})") from None
            report["csv"] = [str(f) for f in files]
    finally:
        store.close()
    if args.json:
        print(json.dumps(report))
        return 0
    if "rliable" in report:
        r = report["rliable"]
        print(
            f"perdpp export: wrote {args.rliable} ({len(r['algorithms'])} algorithms x {len(r['tasks'])} tasks, "
            f"experiment {r['experiment']})"
        )
    if "csv" in report:
        print(f"perdpp export: wrote {len(report['csv'])} CSV files to {args.csv}")
    if "jsonl" in report:
        j = report["jsonl"]
        of = f"{j['cells']} done cells of {j['experiments']} experiment{'s' if j['experiments'] != 1 else ''}"
        if "piece" not in j:
            print(f"perdpp export: wrote {args.jsonl} ({of})")
        elif j["piece"] is None:
            print(f"perdpp export: nothing new for {args.jsonl}: its pieces hold all {j['earlier']} done cells")
        else:
            print(f"perdpp export: wrote {j['piece']} ({of}; {j['earlier']} more are in the folder's earlier pieces)")
    return 0
