"""The archive: ``perdpp export --jsonl`` files, the form in which results travel between machines.

An experiment's archive is one file (``archive/<experiment>.jsonl.xz``) or a folder of pieces
(``archive/<experiment>/001.jsonl.xz``, ``002.jsonl.xz``, ...). A folder suits a grid that runs
over several sessions: ``perdpp export --jsonl archive/E/`` writes the next piece with only the
done cells no earlier piece holds, so each session commits what it ran and nothing twice, and
``perdpp import archive/E/`` reads every piece in name order. A piece holds the experiment lines
too, so each one imports alone.

This module holds what both commands share: the line format and its curve packing, reading a
file's lines, and the pieces of a folder.

Precision. An archive holds every metric exactly (success rates, returns, episode counts and
lengths, the greedy evaluations, every final value) and the per-epoch diagnostics and timings of
``ROUNDED_COLUMNS`` to ``ROUNDED_DIGITS`` significant digits. Those columns are averages of noisy
quantities that the pages show with a few digits; their full float64 spelling
is nearly incompressible and made up half of every archive. Rounding is idempotent, so a store
rebuilt from an archive exports to the same bytes, and two cells are compared in this form
(:func:`content`, :func:`comparable`), so a store that ran a cell finds that cell's archived
copy the same. A cell run again gives its archived metrics and rounded diagnostics (its
timings, which no two runs share, aside).
"""

from __future__ import annotations

import gzip
import json
import lzma
import math
import zlib
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from perdpp.bench.errors import UserError

#: The layout of a ``--jsonl`` line this perdpp writes (see the module docstring).
JSONL_FORMAT = 3
JSONL_SUFFIX = ".jsonl.xz"
#: Every line format ``perdpp import`` reads, with the name ending its files were written with: format 1
#: (gzip, one object per epoch), 2 (xz, curves as columns, every value in full), 3 (format 2 with the
#: diagnostics of ``ROUNDED_COLUMNS`` rounded).
JSONL_FORMATS = {1: ".jsonl.gz", 2: ".jsonl.xz", 3: ".jsonl.xz"}
#: The name endings of export files, each once.
JSONL_ENDINGS = tuple(dict.fromkeys(JSONL_FORMATS.values()))

#: The per-epoch curve columns an archive holds to ``ROUNDED_DIGITS`` significant digits: the learner's and
#: the sampler's diagnostics and the timings. Every other column (the metrics) is held exactly.
ROUNDED_COLUMNS = frozenset(
    {
        "loss",
        "td_mean_abs",
        "q_mean_abs",
        "q_max_abs",
        "target_gap",
        "batch_spread",
        "batch_logdet",
        "reuse_top1",
        "reuse_gini",
        "inclusion_cv",
        "never_drawn",
        "keep_centroid_corr",
        "first_pick_lowest",
        "wall_s",
        "clustering_s",
    }
)
ROUNDED_DIGITS = 4


def _rounded(value: Any) -> Any:
    """A finite non-zero float to ``ROUNDED_DIGITS`` significant digits; anything else as it is."""
    if isinstance(value, float) and value != 0.0 and math.isfinite(value):
        return float(f"{value:.{ROUNDED_DIGITS}g}")
    return value


def round_curve(curve: Any) -> Any:
    """``curve`` (a list of epoch objects, or packed columns) with its ``ROUNDED_COLUMNS`` rounded; idempotent."""
    if isinstance(curve, list):
        return [
            {k: _rounded(v) if k in ROUNDED_COLUMNS else v for k, v in e.items()} if isinstance(e, dict) else e
            for e in curve
        ]
    if isinstance(curve, dict) and isinstance(curve.get("columns"), dict):
        columns = {
            k: [_rounded(x) for x in v] if k in ROUNDED_COLUMNS and isinstance(v, list) else v
            for k, v in curve["columns"].items()
        }
        return {**curve, "columns": columns}
    return curve


def comparable(field: str, value: Any) -> Any:
    """A content field of a cell in the precision an archive holds it (``result``'s curve rounded)."""
    if field == "result" and isinstance(value, dict) and "curve" in value:
        return {**value, "curve": round_curve(value["curve"])}
    return value


def pack_curve(curve: Any) -> Any:
    """A run's per-epoch curve as format 3 writes it: columns where every epoch has the same keys, else as it
    is; either way with ``ROUNDED_COLUMNS`` rounded."""
    curve = round_curve(curve)
    if not isinstance(curve, list) or not curve or not all(isinstance(e, dict) for e in curve):
        return curve
    keys = list(curve[0])
    if any(list(e) != keys for e in curve):
        return curve
    return {"epochs": len(curve), "columns": {k: [e[k] for e in curve] for k in keys}}


def unpack_curve(curve: Any) -> Any:
    """The list of epoch objects of a curve :func:`pack_curve` wrote (a list is returned as it is); raises
    ValueError on columns that do not make one."""
    if not isinstance(curve, dict):
        return curve
    n, columns = curve.get("epochs"), curve.get("columns")
    if (
        set(curve) != {"epochs", "columns"}
        or not isinstance(n, int)
        or isinstance(n, bool)
        or n < 1
        or not isinstance(columns, dict)
        or not columns
    ):
        raise ValueError('result curve columns are not {"epochs": n, "columns": {key: [n values]}}')
    if not all(isinstance(v, list) and len(v) == n for v in columns.values()):
        raise ValueError(f"result curve columns are not all {n} values long")
    return [{k: v[i] for k, v in columns.items()} for i in range(n)]


#: The fields of a cell line that are its content: two lines with the same key and these hold the same run.
CONTENT_FIELDS = ("config_hash", "seed", "revision", "agent", "sampler", "map", "map_digest", "config", "result", "run")
#: How a piece in a folder is named: its number, three digits or more, then the format's ending.
PIECE_DIGITS = 3


class ArchiveFileError(UserError):
    """A line (or file) of an archive that cannot be read: ``file:line: what is wrong``."""


def lines(path: Path) -> Iterator[tuple[int, str]]:
    """(line number, text) of a ``.jsonl.xz``, ``.jsonl.gz`` or plain ``.jsonl`` file; a bad file is one line."""
    opener = lzma.open if path.name.endswith(".xz") else gzip.open if path.name.endswith(".gz") else open
    try:
        with opener(path, "rb") as fh:
            for n, raw in enumerate(fh, 1):
                try:
                    yield n, raw.decode("utf-8")
                except UnicodeDecodeError as exc:
                    raise ArchiveFileError(f"{path}:{n}: not UTF-8 text ({exc.reason})") from None
    except FileNotFoundError:
        raise ArchiveFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ArchiveFileError(f"{path}: is a folder (give files written by perdpp export --jsonl)") from None
    except gzip.BadGzipFile:
        raise ArchiveFileError(f"{path}: not a gzip file (perdpp export --jsonl writes {JSONL_SUFFIX})") from None
    except (EOFError, zlib.error, lzma.LZMAError) as exc:
        packing = "xz" if path.name.endswith(".xz") else "gzip"
        if isinstance(exc, lzma.LZMAError) and "format" in str(exc).lower():
            raise ArchiveFileError(f"{path}: not an xz file (perdpp export --jsonl writes {JSONL_SUFFIX})") from None
        raise ArchiveFileError(f"{path}: damaged or cut-off {packing} data ({exc}); export it again") from None
    except OSError as exc:
        raise ArchiveFileError(f"{path}: cannot read ({exc.strerror or exc})") from None


def pieces(folder: Path) -> list[Path]:
    """The export files in ``folder``, in name order (every ending ``perdpp import`` reads)."""
    return sorted(p for p in folder.iterdir() if p.is_file() and p.name.endswith(JSONL_ENDINGS))


def expand(paths: Iterable[str | Path]) -> list[Path]:
    """``paths`` with each folder replaced by its pieces; one line for a folder that holds none."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = pieces(p)
            if not found:
                raise ArchiveFileError(
                    f"{p}: a folder with no export files in it (pieces end {', '.join(JSONL_ENDINGS)})"
                )
            out += found
        else:
            out.append(p)
    return out


def next_piece(folder: Path) -> Path:
    """The name of the piece after the folder's last numbered one (``001.jsonl.xz`` in an empty folder)."""
    numbers = [int(p.name.split(".", 1)[0]) for p in pieces(folder) if p.name.split(".", 1)[0].isdigit()]
    return folder / f"{max(numbers, default=0) + 1:0{PIECE_DIGITS}d}{JSONL_SUFFIX}"


def content(cell: Mapping[str, Any]) -> str:
    """A cell line's content in one spelling (the curve unpacked, in an archive's precision), for telling
    whether two lines hold one run."""
    fields = {k: cell.get(k) for k in CONTENT_FIELDS}
    result = fields["result"]
    if isinstance(result, dict) and isinstance(result.get("curve"), dict):
        try:
            fields["result"] = {**result, "curve": unpack_curve(result["curve"])}
        except ValueError:
            pass  # compared as written: a damaged curve differs from any sound one
    fields["result"] = comparable("result", fields["result"])
    return json.dumps(fields, sort_keys=True)


def held_cells(files: Iterable[Path]) -> dict[str, tuple[str, str]]:
    """cell key -> (file, content) of every cell line in ``files`` (the first where a key comes twice)."""
    held: dict[str, tuple[str, str]] = {}
    for path in files:
        for n, text in lines(path):
            try:
                obj = json.loads(text)
            except json.JSONDecodeError:
                raise ArchiveFileError(f"{path}:{n}: not JSON (a piece is a perdpp export file)") from None
            if isinstance(obj, dict) and obj.get("kind") == "cell" and isinstance(obj.get("cell_key"), str):
                held.setdefault(obj["cell_key"], (str(path), content(obj)))
    return held
