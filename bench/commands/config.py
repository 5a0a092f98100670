"""``perdpp config``: every configuration key (``--list``), or the resolved config of an agent."""

from __future__ import annotations

import argparse
import json
import shutil
import textwrap

from perdpp.bench.commands.train import AGENT_HELP, build_config
from perdpp.bench.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "config",
        help="list every config key, or show an agent's resolved config and hash",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--list", action="store_true", help="print every key with its default, type and meaning")
    p.add_argument("--agent", help=f"show the resolved config of this agent: {AGENT_HELP}")
    p.add_argument("--sampler", help="with --agent: the sampler (default: the agent's own)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE", help="with --agent")
    p.add_argument("--json", action="store_true", help="JSON output")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from perdpp import agents
    from perdpp.agents.config import KEYS

    if args.agent:
        cfg = build_config(args.agent, args.sampler, args.sets)
        flat = cfg.flat()
        if args.json:
            print(json.dumps({"agent": cfg.label, "config_hash": agents.config_hash(cfg), "config": flat}))
        else:
            print(f"# {cfg.label}, config hash {agents.config_hash(cfg)}")
            for k, v in flat.items():
                print(f"{k} = {json.dumps(v)}")
        return 0
    if not args.list:
        raise UserError("config: give --list or --agent NAME")
    if args.json:
        print(
            json.dumps(
                [
                    {
                        "key": k.key,
                        "default": k.default,
                        "type": k.type,
                        "doc": k.doc,
                        "choices": list(k.choices) if k.choices else None,
                    }
                    for k in KEYS
                ]
            )
        )
        return 0
    for line in key_lines(shutil.get_terminal_size((100, 24)).columns):
        print(line)
    return 0


def key_lines(columns: int) -> list[str]:
    """``--list``'s text: per key a line of key, default and type, its meaning wrapped below it to
    ``columns`` characters (at least 40), indented."""
    from perdpp.agents.config import KEYS

    width = max(len(k.key) for k in KEYS)
    wrap = textwrap.TextWrapper(
        width=max(40, columns), initial_indent="    ", subsequent_indent="    ", break_on_hyphens=False
    )
    lines: list[str] = []
    for k in KEYS:
        lines.append(f"{k.key:<{width}}  {json.dumps(k.default):<12} {k.type}")
        lines += wrap.wrap(k.doc)
    return lines
