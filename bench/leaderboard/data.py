"""A page's per-run data beside it: ``data/<page>.csv``, one row per run.

The columns are ``perdpp export --csv``'s ``results.csv`` ones (the run's identity and
final metrics) plus the configuration keys a page names. The per-epoch curves have one
copy, with everything else of every run: the experiment's ``perdpp export --jsonl``
file under ``archive/``, which ``perdpp import`` reads back into a store (``perdpp
export --csv`` then writes them as ``curves.csv``). A ``data/<page>-curves.csv.gz`` of
an older layout is removed when its page is written.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from perdpp.bench.commands.export import RESULT_COLUMNS, RESULT_ID_COLUMNS
from perdpp.bench.commands.export import _cell as cell  # the export's spelling of a value
from perdpp.bench.leaderboard.format import slug
from perdpp.bench.leaderboard.model import Page

#: Where under a page folder its data goes.
DATA_DIR = "data"


def write_data(page: Page, out: Path, config_keys: Sequence[str] = ()) -> list[Path]:
    """Write the page's runs' CSV under ``out/data/``; returns the file."""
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
    (folder / f"{slug(page.name)}-curves.csv.gz").unlink(missing_ok=True)
    return [res_path]
