"""``perdpp status``: cells done, running and left per experiment in a store."""

from __future__ import annotations

import argparse
import json

from perdpp.bench.store import DEFAULT_STORE, open_existing


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "status",
        help="cells done / running / left per experiment in a results store",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--store", default=DEFAULT_STORE, metavar="FILE", help=f"results store (default {DEFAULT_STORE})")
    p.add_argument(
        "--json",
        action="store_true",
        help='print {"experiments": [{"name", "done", "running", "failed", "left", "total"}, ...]}',
    )
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    store = open_existing(args.store)
    try:
        rows = store.status()
    finally:
        store.close()
    if args.json:
        print(
            json.dumps(
                {
                    "experiments": [
                        {
                            "name": r.name,
                            "done": r.done,
                            "running": r.running,
                            "failed": r.failed,
                            "left": r.left,
                            "total": r.total,
                        }
                        for r in rows
                    ]
                }
            )
        )
        return 0
    if not rows:
        print(f"{args.store}: no experiments yet")
        return 0
    width = max(len("experiment"), *(len(r.name) for r in rows))
    print(f"{'experiment':<{width}}  {'done':>6}  {'running':>7}  {'left':>6}  {'failed':>6}  {'total':>6}")
    for r in rows:
        print(f"{r.name:<{width}}  {r.done:>6}  {r.running:>7}  {r.left:>6}  {r.failed:>6}  {r.total:>6}")
    return 0
