"""``perdpp eval DIR``: greedy evaluation of a run saved with ``perdpp train --save DIR``."""

from __future__ import annotations

import argparse
import json

from perdpp.bench.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval", help="evaluate a saved run greedily and draw its paths", description=__doc__.splitlines()[0]
    )
    p.add_argument("dir", metavar="DIR", help="a directory written by perdpp train --save")
    p.add_argument("--map", help="evaluate on this map instead of the training map (map1, sparse16@3, a file)")
    p.add_argument("--episodes", type=int, default=1, help="greedy episodes per seed (default 1)")
    p.add_argument(
        "--random-starts", action="store_true", help="start each episode from a random free cell (generalisation)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the random start cells (default 0)")
    p.add_argument("--png", metavar="FILE", help="draw the map, the oracle path and each seed's first path")
    p.add_argument("--json", action="store_true", help="print the evaluation as one JSON object")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise UserError("--episodes must be >= 1")
    if args.seed < 0:
        raise UserError("--seed must be >= 0")
    from perdpp import agents

    try:
        report = agents.evaluate(
            args.dir, map=args.map, episodes=args.episodes, random_starts=args.random_starts, seed=args.seed
        )
    except ValueError as exc:
        raise UserError(str(exc).splitlines()[0]) from None
    if args.png:
        from perdpp import envs

        maze = envs.load_map(report["map"])
        paths = {"oracle": envs.solve(maze).path}
        paths.update({f"seed {s['seed']}": s["path"] for s in report["seeds"]})
        try:
            envs.render.draw_png(maze, args.png, paths=paths, title=f"{report['map']}: greedy paths")
        except OSError as exc:
            raise UserError(f"--png: cannot write {args.png}: {exc.strerror or exc}") from None
    if args.json:
        print(json.dumps(report))
        return 0
    print(
        f"{report['map']}: {report['episodes']} episode(s) per seed"
        f"{' from random starts' if report['random_starts'] else ''}; oracle {report['optimal_length']} moves, "
        f"{report['optimal_turns']} turns"
    )
    print(f"{'seed':>5} {'success':>8} {'length':>7} {'turns':>6}")
    for s in report["seeds"]:
        ln = "-" if s["mean_length"] is None else f"{s['mean_length']:.1f}"
        tn = "-" if s["mean_turns"] is None else f"{s['mean_turns']:.1f}"
        print(f"{s['seed']:>5} {s['success_rate']:>8.2f} {ln:>7} {tn:>6}")
    return 0
