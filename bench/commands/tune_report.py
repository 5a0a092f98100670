"""``perdpp tune-report``: write ``tuning.md`` (best parameters, top trials, importances, figures) for a study."""

from __future__ import annotations

import argparse

from perdpp.bench.errors import UserError
from perdpp.bench.tune.defaults import DEFAULT_STORAGE


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tune-report", help="write tuning.md and its figures for a study", description=__doc__.splitlines()[0]
    )
    p.add_argument("--study", required=True, help="study name (as given to perdpp tune --study)")
    p.add_argument("--storage", default=DEFAULT_STORAGE, help=f"journal file or RDB URL (default: {DEFAULT_STORAGE})")
    p.add_argument(
        "--out",
        default="results/leaderboards",
        help="folder for tuning.md and its PNGs (default: results/leaderboards; "
        "--out leaderboards/ refreshes the committed page)",
    )
    p.add_argument("--top", type=int, default=10, help="how many of the best trials to list (default: 10)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.top < 1:
        raise UserError(f"--top: must be at least 1, got {args.top}")
    from perdpp.bench.tune.report import write_report  # matplotlib: only when a report is written

    try:
        path = write_report(args.study, args.storage, args.out, top=args.top)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    print(path)
    return 0
