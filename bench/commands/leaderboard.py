"""``perdpp leaderboard``: markdown pages with figures from a results store.

Writes under ``results/leaderboards/`` by default (git-ignored); the committed
``leaderboards/`` folder is only written when asked for explicitly with
``--out leaderboards/``, so a quick local run never overwrites it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from perdpp.bench import stats
from perdpp.bench.errors import UserError
from perdpp.bench.leaderboard import DEFAULT_OUT
from perdpp.bench.store import DEFAULT_STORE, Store, open_existing


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "leaderboard",
        help="write markdown leaderboards with figures from a results store",
        description=__doc__.splitlines()[0].replace("``", ""),
    )
    p.add_argument("--store", default=DEFAULT_STORE, metavar="FILE", help=f"results store (default {DEFAULT_STORE})")
    p.add_argument(
        "--out",
        default=DEFAULT_OUT,
        metavar="DIR",
        help=f"output folder (default {DEFAULT_OUT}; the committed pages: --out leaderboards/)",
    )
    p.add_argument(
        "--experiment",
        action="append",
        default=[],
        metavar="NAME",
        help="only this experiment (repeatable; default: every experiment in the store)",
    )
    p.add_argument(
        "--reps",
        type=int,
        default=stats.DEFAULT_REPS,
        metavar="N",
        help=f"bootstrap replicates per interval (default {stats.DEFAULT_REPS})",
    )
    p.add_argument(
        "--multi",
        nargs="+",
        metavar="FILE",
        help="instead of a store: write multi.md from JSON-lines files of perdpp train --env multi --json",
    )
    p.set_defaults(func=handle)


def _chosen(store: Store, label: str, names: list[str]) -> list[str]:
    """The experiments to write, checked before any file is: one line if there are none."""
    known = [e["name"] for e in store.experiments()]
    if not known:
        raise UserError(f"{label}: no experiments in this store yet (run perdpp bench first)")
    unknown = [n for n in names if n not in known]
    if unknown:
        raise UserError(f"--experiment: unknown experiment {unknown[0]!r} in {label} (valid: {', '.join(known)})")
    return names or known


#: How many (combination, map) groups of missing cells the warning names one by one.
MISSING_NAMED = 6


def _report_missing(store: Store, experiment: str) -> None:
    """One line naming the cells a page leaves out because they have no finished run yet.

    The first :data:`MISSING_NAMED` (combination, map) groups are named with their seeds;
    the rest are counted per combination, so a grid run halfway stays one readable line.
    """
    missing = store.cells_not_done(experiment)
    if not missing:
        return
    total = next((s.total for s in store.status() if s.name == experiment), len(missing))
    rows: dict[tuple[str, str, str], list[int]] = {}
    for c in missing:
        rows.setdefault((c["label"], c["variant"], c["map"]), []).append(int(c["seed"]))
    groups = list(rows.items())
    parts = [
        " ".join(x for x in (label, variant, m) if x) + " seeds " + ",".join(map(str, seeds))
        for (label, variant, m), seeds in groups[:MISSING_NAMED]
    ]
    rest: dict[str, int] = {}
    for (label, variant, _), seeds in groups[MISSING_NAMED:]:
        key = " ".join(x for x in (label, variant) if x)
        rest[key] = rest.get(key, 0) + len(seeds)
    if rest:
        parts.append("and " + ", ".join(f"{n} more of {key}" for key, n in rest.items()))
    print(
        f"perdpp leaderboard: {experiment}: {len(missing)} of {total} cells not done, left out of its page: "
        f"{'; '.join(parts)} (perdpp status counts them; perdpp bench with the same grid finishes them)",
        file=sys.stderr,
    )


def handle(args: argparse.Namespace) -> int:
    if args.reps < 100:
        raise UserError("--reps must be >= 100")
    if args.multi:
        from perdpp.bench.leaderboard import multi_page

        try:
            page = multi_page.write(
                args.multi, args.out, reps=args.reps, command="perdpp leaderboard --multi " + " ".join(args.multi)
            )
        except ValueError as exc:
            raise UserError(str(exc)) from None
        print(f"perdpp leaderboard: wrote {page}", file=sys.stderr)
        return 0
    from perdpp.bench.leaderboard import write_leaderboards

    store = open_existing(args.store)
    out = Path(args.out)
    made = not out.exists()
    try:
        chosen = _chosen(store, args.store, args.experiment)
        files = write_leaderboards(
            store, out, experiments=args.experiment or None, reps=args.reps, store_label=args.store
        )
        for name in chosen:
            _report_missing(store, name)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        where = exc.filename or args.out
        raise UserError(f"--out {args.out}: cannot write {where} ({exc.strerror or exc})") from None
    finally:
        store.close()
        if made and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # a failed run leaves no empty folder behind
    pages = [f for f in files if f.suffix == ".md" and f.name != "index.md"]
    data = [f for f in files if f.suffix != ".md"]
    print(
        f"perdpp leaderboard: wrote {len(pages)} page(s), index.md and {len(data)} data file(s) to {args.out}",
        file=sys.stderr,
    )
    for f in [*pages, *data]:
        print(f)
    return 0
