"""perdpp tune: hyperparameter search over the configuration namespace with Optuna.

Runs (or resumes: same command) a study whose objective is the mean over maps and seeds
of the normalised area under the success-rate curve (perdpp.bench.tune.objective). See
perdpp.bench.tune.space for the default space, the extras and the --space TOML format,
and perdpp.bench.tune.storage for journal files versus RDB URLs.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

from perdpp.bench.errors import UserError
from perdpp.bench.tune.defaults import DEFAULT_STORAGE, DEFAULT_TRAINER, PRUNERS

if TYPE_CHECKING:  # Optuna loads when a study runs, not for --help
    from perdpp.bench.tune.spec import TuneSpec
    from perdpp.bench.tune.study import TuneResult
    from perdpp.bench.tune.trainer import Trainer

# Keys the command sets itself, per map and per trial.
_RESERVED = {"env.map": "--maps"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tune",
        help="hyperparameter search with Optuna (resumable, several workers or machines)",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--agent", default="pded", help="agent registry name (default: pded)")
    p.add_argument("--maps", default="map1,map2,map3", help="comma-separated maps (default: map1,map2,map3)")
    p.add_argument(
        "--seeds",
        default="0-4",
        help="tuning seeds, e.g. 0-4 or 0,3,5 (default: 0-4); evaluate the result on other seeds",
    )
    p.add_argument(
        "--trials",
        type=int,
        default=30,
        help="the study's total of finished (complete + pruned) trials, shared by all workers and "
        "machines (default: 30)",
    )
    p.add_argument("--study", default=None, help="study name (default: the agent's name)")
    p.add_argument(
        "--storage",
        default=DEFAULT_STORAGE,
        help=f"journal file path for one machine, or an RDB URL (postgresql://...) for many "
        f"(default: {DEFAULT_STORAGE})",
    )
    p.add_argument("--workers", type=int, default=1, help="worker processes on this machine (default: 1)")
    p.add_argument(
        "--epochs",
        type=int,
        default=None,
        help="epochs per map per trial (default: the config's train.epochs; fewer makes trials cheaper)",
    )
    p.add_argument("--space", default=None, metavar="FILE", help="TOML file overriding parameter ranges")
    p.add_argument(
        "--extra",
        default=None,
        metavar="NAMES",
        help="extra parameters to search, comma-separated (perdpp tune --extra list names them)",
    )
    p.add_argument("--pruner", default="median", choices=PRUNERS, help="trial pruner (default: median)")
    p.add_argument(
        "--pruner-warmup",
        type=int,
        default=None,
        metavar="EPOCHS",
        help="epochs of a trial (counted over its maps) before the median pruner judges, or "
        "Hyperband's smallest budget (default: half / a quarter of one map's epochs)",
    )
    p.add_argument(
        "--pruner-startup",
        type=int,
        default=5,
        metavar="N",
        help="median pruner: finished trials before it prunes at all (default: 5)",
    )
    p.add_argument("--sampler-seed", type=int, default=0, help="TPE seed (worker i uses a seed derived from it)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="overrides",
        help="fix a configuration key for every trial (repeatable)",
    )
    p.add_argument(
        "--trainer",
        default=DEFAULT_TRAINER,
        metavar="MODULE:NAME",
        help="object with key_types/check/epochs/train (default: the agents package)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no per-trial lines on stderr")
    p.set_defaults(func=_run)


def _split(text: str, what: str) -> list[str]:
    items = [x.strip() for x in text.split(",")]
    if not text.strip() or any(not x for x in items):
        raise UserError(f"--{what}: empty item in {text!r}")
    if len(set(items)) != len(items):
        raise UserError(f"--{what}: repeated item in {text!r}")
    return items


def _overrides(pairs: list[str], key_types: dict[str, str]) -> dict[str, object]:
    out: dict[str, object] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UserError(f"--set: expected KEY=VALUE, got {pair!r}")
        if key not in key_types:
            raise UserError(f"--set: unknown config key {key!r} (perdpp config --list shows them)")
        if key in _RESERVED:
            raise UserError(f"--set {key}: use {_RESERVED[key]}")
        out[key] = value
    return out


def build_spec(args: argparse.Namespace, trainer: Trainer) -> TuneSpec:
    """The study settings from the command line; ``UserError`` on any bad option."""
    from perdpp.bench.limits import parse_seeds
    from perdpp.bench.tune.space import build_space, parse_extras, read_space_file
    from perdpp.bench.tune.spec import TuneSpec

    try:
        key_types = dict(trainer.key_types())
        seeds = parse_seeds(args.seeds)
        maps = _split(args.maps, "maps")
        fixed = _overrides(args.overrides, key_types)
        file_ranges = read_space_file(args.space) if args.space else {}
        space = build_space(
            key_types,
            parse_extras(args.extra),
            file_ranges,
            where=f"--space {args.space}" if args.space else "--space",
            unused=trainer.unused_keys(args.agent, {**fixed, "env.map": maps[0]}),
        )
        both = sorted(set(fixed) & set(space.keys))
        if both:
            raise UserError(
                f"--set {both[0]}: that key is also searched; fix it or search it, not both "
                f"(a space file can disable it with enabled = false)"
            )
        if "train.epochs" in fixed:
            if args.epochs is not None:
                raise UserError("--set train.epochs and --epochs given: use --epochs")
            args.epochs = int(str(fixed.pop("train.epochs")))
        epochs = args.epochs
        if epochs is None:
            epochs = trainer.epochs(args.agent, {**fixed, "env.map": maps[0]})
    except ValueError as exc:
        raise UserError(str(exc)) from None
    return TuneSpec(
        study=args.study or args.agent,
        storage=args.storage,
        agent=args.agent,
        maps=tuple(maps),
        seeds=tuple(seeds),
        trials=args.trials,
        epochs=int(epochs),
        space=space,
        fixed=tuple(sorted(fixed.items())),
        pruner=args.pruner,
        pruner_warmup=args.pruner_warmup,
        pruner_startup=args.pruner_startup,
        sampler_seed=args.sampler_seed,
        workers=args.workers,
        trainer=args.trainer,
        quiet=args.quiet,
    )


def _summary(spec: TuneSpec, r: TuneResult) -> str:
    lines = [
        f"study {r.study}: {r.finished}/{spec.trials} finished ({r.complete} complete, {r.pruned} pruned), "
        f"{r.failed} failed, {r.running} running; storage {spec.storage}"
    ]
    if r.recovery.failed or r.recovery.retried:
        lines.append(
            f"recovered: failed {r.recovery.failed or 'none'} (worker gone), retried {r.recovery.retried or 'none'}"
        )
    if r.best_value is not None:
        lines.append(f"best objective {r.best_value:.4f}:")
        lines += [f"  {k} = {v}" for k, v in r.best_params.items()]
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> int:
    from perdpp.bench.tune.space import extra_names
    from perdpp.bench.tune.study import execute, prepare
    from perdpp.bench.tune.trainer import load_trainer

    if args.extra == "list":
        print("\n".join(extra_names()))
        return 0
    try:
        trainer = load_trainer(args.trainer)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    spec = build_spec(args, trainer)
    try:
        prepared = prepare(spec, trainer)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    result = execute(spec, prepared)
    if args.json:
        print(
            json.dumps(
                {
                    "study": result.study,
                    "trials": spec.trials,
                    "finished": result.finished,
                    "complete": result.complete,
                    "pruned": result.pruned,
                    "failed": result.failed,
                    "running": result.running,
                    "best_value": result.best_value,
                    "best_params": result.best_params,
                    "recovered_failed": result.recovery.failed,
                    "retried": result.recovery.retried,
                    "worker_exits": result.worker_exits,
                }
            )
        )
    else:
        print(_summary(spec, result))
    if result.finished < spec.trials:
        bad = [c for c in result.worker_exits if c != 0]
        why = f"a worker exited with code {bad[0]}" if bad else "the workers stopped early"
        print(
            f"perdpp tune: study {spec.study} has {result.finished} of {spec.trials} trials: {why}; "
            f"rerun the same command to resume",
            file=sys.stderr,
        )
        return 1
    return 0
