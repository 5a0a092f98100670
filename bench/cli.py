"""The ``perdpp`` command: a thin face over functions the tests call directly.

Each subcommand lives in ``bench/commands/<name>.py`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a handler
``(args) -> int``. User mistakes surface as one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from bench.errors import UserError

# Order is the order shown in --help.
COMMANDS = (
    "maze",
    "train",
    "eval",
    "config",
    "bench",
    "status",
    "leaderboard",
    "export",
    "tune",
    "tune_report",
    "microbench",
)


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad option as one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UserError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="perdpp", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"bench.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"bench.commands.{name}":
                continue  # a command not built yet is simply absent from --help
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.func(args) or 0)
    except UserError as exc:
        msg = str(exc)
        if not msg.startswith("perdpp"):
            msg = f"perdpp: {msg}"
        print(msg.splitlines()[0] if msg else "perdpp: error", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("perdpp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
