"""A page's per-run data beside it: ``data/<page>.csv`` (one row per run) and ``data/<page>-curves.csv.gz``.

The columns are ``perdpp export --csv``'s ``results.csv`` and ``curves.csv`` ones (the run's
identity, its final metrics; per epoch the store's epoch columns), plus the configuration
keys a page names and, in the curves, every other numeric per-epoch key the runs record
(diagnostics), so a page's tables can be recomputed from its data alone. The gzip header
carries no time stamp: the same runs give the same bytes.
"""

from __future__ import annotations

import csv
import gzip
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from perdpp.bench.commands.export import RESULT_COLUMNS, RESULT_ID_COLUMNS
from perdpp.bench.commands.export import _cell as cell  # the export's spelling of a value
from perdpp.bench.leaderboard.format import slug
from perdpp.bench.leaderboard.model import Page
from perdpp.bench.store import EPOCH_COLUMNS

#: Where under a page folder its data goes.
DATA_DIR = "data"


def write_data(page: Page, out: Path, config_keys: Sequence[str] = ()) -> list[Path]:
    """Write the page's runs' CSV and curves under ``out/data/``; returns the two files."""
    folder = out / DATA_DIR
    folder.mkdir(parents=True, exist_ok=True)
    runs = page.all_runs
    ids = list(RESULT_ID_COLUMNS)

    def id_cells(r: dict[str, Any]) -> list[Any]:
        return [r.get("experiment", page.name) if c == "experiment" else cell(r.get(c)) for c in ids]

    def config_cells(r: dict[str, Any]) -> list[Any]:
        from perdpp.bench.leaderboard.sections.header import config_value

        return [cell(config_value(r, k)) for k in config_keys]

    res_path = folder / f"{slug(page.name)}.csv"
    with open(res_path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow([*ids, *config_keys, *RESULT_COLUMNS])
        for r in runs:
            w.writerow([*id_cells(r), *config_cells(r), *[cell(r["result"].get(c)) for c in RESULT_COLUMNS]])
    base = ("epoch", *EPOCH_COLUMNS)
    extra = sorted({k for r in runs for e in r["result"].get("curve") or [] for k, v in e.items()
                    if k not in base and isinstance(v, (int, float, bool))})
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow([*ids, *config_keys, *base, *extra])
    for r in runs:
        head = [*id_cells(r), *config_cells(r)]
        for e in r["result"].get("curve") or []:
            w.writerow([*head, *[cell(e.get(c)) for c in (*base, *extra)]])
    cur_path = folder / f"{slug(page.name)}-curves.csv.gz"
    with open(cur_path, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0, filename="") as gz:
        gz.write(buf.getvalue().encode("utf-8"))
    return [res_path, cur_path]
