"""``perdpp microbench TARGET``: run a microbenchmark and write its leaderboard page.

Each target is a module ``bench.microbench.<target>`` exposing
``run(out: pathlib.Path, quick: bool = False) -> str``; it measures, writes the
markdown page to ``out`` and returns it. The page is ``<target>.md``, or
``<PAGE>.md`` when the module sets ``PAGE``. Pages go to ``results/leaderboards/``
unless ``--out`` names another folder (``--out leaderboards/`` refreshes the
committed pages).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
from pathlib import Path

import perdpp.bench.microbench as microbench_pkg
from perdpp.bench.errors import UserError


def targets() -> list[str]:
    """Names of the available microbenchmark targets (modules in bench.microbench)."""
    return sorted(m.name for m in pkgutil.iter_modules(microbench_pkg.__path__) if not m.name.startswith("_"))


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("microbench", help="run a microbenchmark (samplers, train, ...) and write its page")
    p.add_argument("target", help=f"what to measure: {', '.join(targets()) or '(none installed)'}")
    p.add_argument(
        "--out", default="results/leaderboards", help="folder for the markdown page (default: results/leaderboards)"
    )
    p.add_argument("--quick", action="store_true", help="fewer sizes and repetitions (a smoke run, not for reporting)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    valid = targets()
    if args.target not in valid:
        raise UserError(f"unknown microbench target {args.target!r}; valid: {', '.join(valid)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    module = importlib.import_module(f"perdpp.bench.microbench.{args.target}")
    page = module.run(out / f"{getattr(module, 'PAGE', args.target)}.md", quick=args.quick)
    print(page)
    return 0
