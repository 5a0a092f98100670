"""``perdpp eval DIR``: greedy evaluation of a run saved with ``perdpp train --save DIR``.

A maze run: success rate, moves and turns per seed (``--map``, ``--random-starts`` and
``--png`` apply). A Gymnasium run: ``--episodes`` greedy episodes per seed, reset with the
same seeds for every trained seed (from ``--seed``), each ending at the task's time limit
(or at ``envs.gym_spec.UNLIMITED_EVAL_STEPS`` for an id without one); per seed the mean and
standard deviation of the return and the mean episode length.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from perdpp.bench.errors import UserError

#: The options of a maze run only, as typed.
MAZE_OPTIONS = ("--map", "--random-starts", "--png")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval",
        help="evaluate a saved run greedily (maze runs: and draw its paths)",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("dir", metavar="DIR", help="a directory written by perdpp train --save")
    p.add_argument(
        "--map", help="maze runs: evaluate on this map instead of the training map (map1, sparse16@3, a file)"
    )
    p.add_argument("--episodes", type=int, default=1, help="greedy episodes per seed (default 1)")
    p.add_argument(
        "--random-starts",
        action="store_true",
        help="maze runs: start each episode from a random free cell (generalisation)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the random start cells (maze) or of the episodes' reset seeds (Gymnasium) (default 0)",
    )
    p.add_argument("--png", metavar="FILE", help="maze runs: draw the map, the oracle path and each seed's first path")
    p.add_argument("--json", action="store_true", help="print the evaluation as one JSON object")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise UserError("--episodes must be >= 1")
    if args.seed < 0:
        raise UserError("--seed must be >= 0")
    from perdpp.agents.persist import evaluate_gym, evaluate_networks, load_run

    try:
        cfg, _, nets = load_run(args.dir)
        if cfg.env.kind == "gym":
            _refuse_maze_options(args, cfg.env.map)
            report = evaluate_gym(cfg, nets, episodes=args.episodes, seed=args.seed)
        else:
            report = evaluate_networks(
                cfg, nets, map=args.map, episodes=args.episodes, random_starts=args.random_starts, seed=args.seed
            )
    except ValueError as exc:
        raise UserError(str(exc).splitlines()[0]) from None
    if report.get("kind") == "gym":
        return _print_gym(report, args.json)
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


def _refuse_maze_options(args: argparse.Namespace, env_id: str) -> None:
    """A one-line ``UserError`` when a maze-only option is given for a Gymnasium run."""
    given = [
        flag for flag, on in zip(MAZE_OPTIONS, (args.map is not None, args.random_starts, args.png is not None)) if on
    ]
    if given:
        what = "a maze option" if len(given) == 1 else "maze options"
        raise UserError(
            f"{', '.join(given)}: {what}, not for {args.dir} (a Gymnasium run on {env_id}); "
            "valid for it: --episodes, --seed, --json"
        )


def _print_gym(report: dict[str, Any], as_json: bool) -> int:
    if as_json:
        print(json.dumps(report))
        return 0
    limit = (
        f"time limit {report['max_episode_steps']} steps"
        if report["max_episode_steps"] is not None
        else f"no time limit, cut at {report['step_limit']} steps"
    )
    print(
        f"{report['map']}: {report['episodes']} greedy episode(s) per seed, reset seeds from --seed "
        f"{report['seed']} ({limit})"
    )
    print(f"{'seed':>5} {'return':>9} {'std':>8} {'length':>8}")
    for s in report["seeds"]:
        print(f"{s['seed']:>5} {s['mean_return']:>9.2f} {s['std_return']:>8.2f} {s['mean_length']:>8.1f}")
    return 0
