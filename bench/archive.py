"""The archive: ``perdpp export --jsonl`` files, the form in which results travel between machines.

An experiment's archive is one file (``archive/<experiment>.jsonl.xz``) or a folder of pieces
(``archive/<experiment>/001.jsonl.xz``, ``002.jsonl.xz``, ...). A folder suits a grid that runs
over several sessions: ``perdpp export --jsonl archive/E/`` writes the next piece with only the
done cells no earlier piece holds, so each session commits what it ran and nothing twice, and
``perdpp import archive/E/`` reads every piece in name order. A piece holds the experiment lines
too, so each one imports alone.

This module holds what both commands share: the line format and its curve packing, reading a
file's lines, and the pieces of a folder.
"""

from __future__ import annotations

import gzip
import json
import lzma
import zlib
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from perdpp.bench.errors import UserError

#: The layout of a ``--jsonl`` line this perdpp writes (see the module docstring).
JSONL_FORMAT = 2
JSONL_SUFFIX = ".jsonl.xz"
#: Every line format ``perdpp import`` reads, with the name ending its files were written with.
JSONL_FORMATS = {1: ".jsonl.gz", 2: ".jsonl.xz"}


def pack_curve(curve: Any) -> Any:
    """A run's per-epoch curve as format 2 writes it: columns where every epoch has the same keys, else as it is."""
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
    endings = tuple(JSONL_FORMATS.values())
    return sorted(p for p in folder.iterdir() if p.is_file() and p.name.endswith(endings))


def expand(paths: Iterable[str | Path]) -> list[Path]:
    """``paths`` with each folder replaced by its pieces; one line for a folder that holds none."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = pieces(p)
            if not found:
                raise ArchiveFileError(
                    f"{p}: a folder with no export files in it (pieces end {', '.join(JSONL_FORMATS.values())})"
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
    """A cell line's content in one spelling (the curve unpacked), for telling whether two lines hold one run."""
    fields = {k: cell.get(k) for k in CONTENT_FIELDS}
    result = fields["result"]
    if isinstance(result, dict) and isinstance(result.get("curve"), dict):
        try:
            fields["result"] = {**result, "curve": unpack_curve(result["curve"])}
        except ValueError:
            pass  # compared as written: a damaged curve differs from any sound one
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
