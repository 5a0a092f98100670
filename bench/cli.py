"""The ``perdpp`` command: a thin face over functions the tests call directly.

Each subcommand lives in ``bench/commands/<name>.py`` (``<name>_.py`` where the
word is a Python keyword: ``import``) and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a handler
``(args) -> int``. A command module imports only the standard library and light
suite modules at its top; torch, optuna, numba and scikit-learn load inside the
handler that needs them, so ``--help`` is fast. User mistakes surface as one
line on stderr and exit code 2; output into a closed pipe (``| head``) ends the
command quietly with status 0.
"""

from __future__ import annotations

import argparse
import importlib
import keyword
import os
import re
import sys
from collections.abc import Sequence

from perdpp import __version__
from perdpp.bench.errors import UserError
from perdpp.bench.executors.lifecycle import stacks_on_usr1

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
    "import",
    "tune",
    "tune_report",
    "microbench",
)


_ROLE = re.compile(r":[a-z]+:`~?([^`<]+?)(?:\s*<[^>]*>)?`")


def plain(text: str) -> str:
    """Docstring markup (``code``, :func:`name`) as plain words for the terminal."""
    return _ROLE.sub(r"\1", text).replace("``", "")


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad option as one line and exit code 2, with help in plain words."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UserError(f"{self.prog}: {message}")

    def format_help(self) -> str:
        return plain(super().format_help())

    def format_usage(self) -> str:
        return plain(super().format_usage())


def _module(name: str) -> str:
    """The module of command ``name`` (a keyword such as ``import`` cannot name a module)."""
    return f"perdpp.bench.commands.{name}_" if keyword.iskeyword(name) else f"perdpp.bench.commands.{name}"


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The full parser, or (``only``) one with just that command's module imported.

    Importing a command module may pull in torch or optuna; ``perdpp maze ...``
    should not pay for that, so :func:`main` imports only the command it runs.
    """
    parser = _Parser(
        prog="perdpp",
        description="perdpp-bench: PER, DPP and PER-DPP replay samplers and Elastic DQN on grid mazes.",
    )
    parser.add_argument("--version", action="version", version=f"perdpp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS if only is None else (only,):
        importlib.import_module(_module(name)).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    stacks_on_usr1()
    try:
        argv = list(sys.argv[1:] if argv is None else argv)
        first = argv[0].replace("-", "_") if argv else ""
        parser = build_parser(first if first in COMMANDS else None)
        if not argv:
            parser.print_help()
            return 0
        args = parser.parse_args(argv)
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, inside the handler below
        return code
    except BrokenPipeError:
        # The reader went away (``| head``): stop quietly. Point stdout at devnull so the
        # interpreter's own flush at exit does not raise again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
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
