"""``perdpp bench``: run a benchmark grid into the results store (resumable).

The grid comes from flags (``--agents/--samplers`` crossed, or ``--runs``
pairs, with ``--maps`` and ``--seeds``), a TOML experiment file
(``--config``), or a shipped preset (``--preset``); flags given with a file or
preset override its fields and ``--set`` adds config overrides. Every cell's
configuration is validated before the store is touched.

Before anything runs, an existing store is checked (a damaged one is refused) and
the grid's cells claimed by a bench this host cannot vouch for are reported on one
line: a claim from another host is waited for (until its lease runs out), a lease
from the future stops the command; ``--clear-leases`` hands both kinds back first.
SIGTERM stops the command as Ctrl-C does: finished cells stay, running ones are
handed back, one line, exit code 143. ``--claim-for DURATION`` stops it gently
instead, for a machine held for a known time (a batch job, a session): no group is
claimed once the duration has passed, the running groups finish and are committed,
and the command ends with the cells left named on one line (exit code 0); the same
command resumes them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType

from perdpp.bench.errors import UserError
from perdpp.bench.executors import EXECUTORS
from perdpp.bench.grid import Experiment, GridError, GridSpec, expand, load_file, load_preset, merge_flags, preset_names
from perdpp.bench.store import DEFAULT_LEASE_S, DEFAULT_STORE, MAX_LEASE_S, Store, StoreError

#: The exit code after SIGTERM (128 + 15, as a shell reports it).
TERMINATED = 143


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench",
        help="run a benchmark grid (agents x samplers x maps x seeds) into the results store",
        description=__doc__.splitlines()[0].replace("``", ""),
    )
    src = p.add_argument_group("what to run")
    src.add_argument("--preset", metavar="NAME", help=f"a shipped preset: {', '.join(preset_names())}")
    src.add_argument("--config", metavar="FILE", help="a TOML experiment file (fields as in bench/presets/*.toml)")
    src.add_argument("--agents", metavar="A,B", help="agents to cross with --samplers (e.g. dqn,elastic,pded)")
    src.add_argument("--samplers", metavar="S,T", help="samplers to cross with --agents (default: each agent's own)")
    src.add_argument(
        "--runs", metavar="A:S,B", help="explicit agent[:sampler] pairs, e.g. dqn:uniform,elastic:uniform,pded"
    )
    src.add_argument("--maps", metavar="M,N", help="maps: map1..map3, <family>@<seed>, <family>@a-b, or files")
    src.add_argument("--seeds", metavar="SEEDS", help="seeds, e.g. 0-9 or 0,3,5 (default 0, or the preset's)")
    src.add_argument(
        "--set",
        dest="sets",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="config override for every cell (repeatable; perdpp config --list shows the keys)",
    )
    src.add_argument(
        "--experiment",
        metavar="NAME",
        help="experiment name in the store (default: the preset's or file's name, 'adhoc' for flags)",
    )
    src.add_argument(
        "--params",
        metavar="best:STUDY",
        help="start from a tuning study's best parameters (perdpp tune); --set still wins",
    )
    src.add_argument(
        "--tune-storage",
        metavar="URL|PATH",
        help="where --params finds the study (default: perdpp tune's default journal file)",
    )
    src.add_argument("--group-size", type=int, metavar="N", help="at most N seeds per lockstep group (default: all)")
    page = p.add_argument_group("what the page shows (the [page] table of an experiment file)")
    page.add_argument(
        "--page-sections",
        metavar="A,B",
        help="sections after the header: crossing, levelling, transfer, profiles, sampler_diag",
    )
    page.add_argument("--primary", metavar="X,Y", help="the primary comparison, named before the run: two samplers")
    page.add_argument("--second", metavar="A,B", help="the second comparison: two step:sampler combinations")
    run = p.add_argument_group("how to run")
    run.add_argument("--store", default=DEFAULT_STORE, metavar="FILE", help=f"results store (default {DEFAULT_STORE})")
    run.add_argument("--executor", default="local", choices=EXECUTORS, help="local worker processes or a Ray cluster")
    run.add_argument("--workers", type=int, default=1, metavar="N", help="local worker processes (default 1)")
    run.add_argument("--address", metavar="ADDR", help="Ray cluster address (default: start a local Ray)")
    run.add_argument(
        "--ship-wheel",
        nargs="?",
        const="build",
        metavar="WHEEL",
        help="Ray: install the suite on workers that lack it, from this wheel (no value: build it "
        "from the checkout into results/wheels/)",
    )
    run.add_argument("--fresh", action="store_true", help="ignore earlier results of these cells and rerun them")
    run.add_argument("--dry-run", action="store_true", help="print one line per cell and run nothing")
    run.add_argument("--json", action="store_true", help="with --dry-run: print the cells as one JSON object")
    run.add_argument(
        "--lease-s",
        type=float,
        default=DEFAULT_LEASE_S,
        metavar="S",
        help=f"claim lease in seconds, renewed by the worker (default {DEFAULT_LEASE_S:g})",
    )
    run.add_argument(
        "--clear-leases",
        action="store_true",
        help="first hand back this grid's cells claimed from another host or with a lease from the future "
        "(when the bench holding them is gone)",
    )
    run.add_argument(
        "--claim-for",
        metavar="DURATION",
        help="claim no new lockstep group after this long (e.g. 5400, 90m, 1.5h); running groups finish, "
        "the rest is left for the same command to resume (default: no limit)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=handle)


#: The units ``--claim-for`` takes, in seconds.
DURATION_UNITS = {"": 1.0, "s": 1.0, "m": 60.0, "h": 3600.0}


def parse_duration(text: str) -> float:
    """``--claim-for``'s value in seconds: a positive number with an optional unit s, m or h."""
    value = text.strip().lower()
    unit = value[-1:] if value[-1:] in ("s", "m", "h") else ""
    try:
        seconds = float(value[: len(value) - len(unit)]) * DURATION_UNITS[unit]
    except ValueError:
        seconds = math.nan
    if not (math.isfinite(seconds) and seconds > 0):
        raise UserError(f"--claim-for must be a positive duration such as 5400, 90m or 1.5h, got {text!r}")
    return seconds


def _tuned_sets(params: str, storage: str | None) -> list[str]:
    """``best:STUDY`` -> that study's best parameters as ``KEY=VALUE`` strings."""
    kind, _, study = params.partition(":")
    if kind != "best" or not study:
        raise UserError(f"--params {params!r}: expected best:STUDY (a study made by perdpp tune)")
    from perdpp.bench.tune import best_params

    try:
        best = best_params(study, storage)
    except ValueError as exc:
        raise UserError(f"--params {params}: {str(exc).splitlines()[0]}") from None
    return [f"{k}={v}" for k, v in best.items()]


def spec_from_args(args: argparse.Namespace) -> GridSpec:
    """The grid spec the arguments describe (preset/file first, flags on top)."""
    if args.preset and args.config:
        raise UserError("give --preset or --config, not both")
    try:
        if args.preset:
            base = load_preset(args.preset)
        elif args.config:
            base = load_file(args.config)
        else:
            base = GridSpec()
        sets, name = list(args.sets), args.experiment
        if args.params:
            tuned = _tuned_sets(args.params, args.tune_storage)
            sets = tuned + sets
            name = name or f"{base.name or 'bench'}-{args.params.replace(':', '-')}"
        spec = merge_flags(
            base,
            name=name,
            runs=args.runs,
            agents=args.agents,
            samplers=args.samplers,
            maps=args.maps,
            seeds=args.seeds,
            sets=sets,
            page_sections=args.page_sections,
            primary=args.primary,
            second=args.second,
        )
    except GridError as exc:
        raise UserError(str(exc)) from None
    if args.runs and (args.agents or args.samplers):
        raise UserError("give either --runs or --agents/--samplers, not both")
    if args.group_size is not None:
        if args.group_size < 0:
            raise UserError("--group-size must be >= 0")
        spec.group_size = args.group_size
    return spec


def experiment_from_args(args: argparse.Namespace) -> Experiment:
    """Expand and validate the grid; every mistake is a one-line ``UserError``."""
    try:
        return expand(spec_from_args(args))
    except GridError as exc:
        raise UserError(str(exc)) from None


def capped_workers(asked: int, groups: int, cores: int | None = None) -> int:
    """``--workers`` bounded by this machine's cores and by the grid's lockstep groups (a worker trains one
    group at a time); a larger request is reduced and says so on stderr."""
    if cores is None:
        from perdpp.bench.executors.local import available_cpus

        cores = available_cpus()
    cap = max(1, min(cores, groups))
    if asked > cap:
        why = f"{cores} cores" if cores <= groups else f"{groups} lockstep group{'s' if groups != 1 else ''} to run"
        print(f"perdpp bench: --workers {asked}: using {cap} ({why})", file=sys.stderr)
        return cap
    return asked


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C's ``KeyboardInterrupt`` is, so the same hand-back runs."""


#: Seconds after which a SIGTERM that arrived inside the JIT compiler's callbacks is delivered again.
REDELIVER_S = 0.2


def sigterm_handler(signum: int, frame: FrameType | None) -> None:
    """Raise :class:`Terminated` once (later SIGTERMs are ignored). A signal that lands in llvmlite's ctypes
    callbacks (numba compiling a kernel) is sent again after :data:`REDELIVER_S`: an exception raised
    there is printed and dropped, and the bench would go on."""
    if frame is not None and "llvmlite" in frame.f_code.co_filename:
        timer = threading.Timer(REDELIVER_S, os.kill, (os.getpid(), signal.SIGTERM))
        timer.daemon = True
        timer.start()
        return
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise Terminated


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """In the main thread, turn SIGTERM into :class:`Terminated` (once: a second SIGTERM
    during the hand-back is ignored); the old handler is back afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    old = signal.signal(signal.SIGTERM, sigterm_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _when(t: float) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t)) if abs(t) < 1e11 else f"{t:.3g} s after 1970"


def check_leases(store_path: str, exp: Experiment, clear: bool) -> None:
    """Check an existing store and report the grid's foreign claims (see the module docstring).

    Raises ``StoreError`` for a damaged store and ``UserError`` for leases from the future
    (unless ``clear``); prints one line to stderr for claims from another host.
    """
    path = Path(store_path)
    if not path.is_file() or path.stat().st_size == 0:
        return
    keys = [c.key for c in exp.cells]
    with Store(path, create=False) as store:
        held = store.foreign_leases(keys)
        if not held:
            return
        owners = sorted({d["owner"] for d in held})
        named = ", ".join(owners[:3]) + (f" and {len(owners) - 3} more" if len(owners) > 3 else "")
        if clear:
            n = store.clear_leases(keys)
            print(
                f"perdpp bench: --clear-leases: handed back {n} claimed cell(s) of {exp.name} ({named})",
                file=sys.stderr,
            )
            return
    future = [d for d in held if d["why"] == "future"]
    if future:
        d = max(future, key=lambda d: d["lease_expires"])
        raise UserError(
            f"perdpp bench: {len(future)} cell(s) of {exp.name} in {store_path} hold a lease from the future "
            f"({d['owner']}: claimed {_when(d['claimed_at'])}, lease ends {_when(d['lease_expires'])}; this clock "
            f"reads {_when(time.time())}), which no bench waits out: rerun with --clear-leases"
        )
    ends = max(d["lease_expires"] for d in held) - time.time()
    print(
        f"perdpp bench: {len(held)} cell(s) of {exp.name} are claimed by {named} (lease ends in {ends:.0f} s, "
        f"renewed while that bench runs); waiting for them (if that bench is gone, rerun with --clear-leases)",
        file=sys.stderr,
    )


def handle(args: argparse.Namespace) -> int:
    if args.workers < 1:
        raise UserError("--workers must be >= 1")
    if not (math.isfinite(args.lease_s) and 0 < args.lease_s <= MAX_LEASE_S):
        raise UserError(f"--lease-s must be a number of seconds in (0, {MAX_LEASE_S:g}], got {args.lease_s}")
    if args.address and args.executor != "ray":
        raise UserError("--address needs --executor ray")
    if args.ship_wheel and args.executor != "ray":
        raise UserError("--ship-wheel needs --executor ray")
    claim_s = parse_duration(args.claim_for) if args.claim_for is not None else None
    exp = experiment_from_args(args)
    if args.dry_run:
        groups = exp.groups()
        if args.json:
            print(
                json.dumps(
                    {
                        "experiment": exp.name,
                        "groups": len(groups),
                        "cells": [
                            {
                                "label": c.label,
                                "map": c.map,
                                "seed": c.seed,
                                "config_hash": c.config_hash,
                                "variant": c.variant,
                            }
                            for c in exp.cells
                        ],
                    }
                )
            )
            return 0
        for c in exp.cells:
            print(c.line())
        print(
            f"{len(exp.cells)} cells in {len(groups)} lockstep groups (experiment {exp.name}); nothing run",
            file=sys.stderr,
        )
        return 0
    if args.executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise UserError("--executor ray needs Ray: pip install 'perdpp-bench[ray]'") from None
    from perdpp.bench.executors.experiment import run_experiment

    ray_init = None
    if args.ship_wheel:
        from perdpp.bench.executors import ship

        try:
            wheel = ship.build_wheel("results/wheels") if args.ship_wheel == "build" else args.ship_wheel
            ray_init = {"runtime_env": ship.runtime_env(wheel)}
        except ValueError as exc:
            raise UserError(str(exc)) from None
    workers = args.workers
    if args.executor == "local":
        workers = capped_workers(args.workers, len(exp.groups()))
    t0 = time.monotonic()
    claim_until = None if claim_s is None else time.time() + claim_s
    try:
        check_leases(args.store, exp, args.clear_leases)
        with sigterm_as_interrupt():
            out = run_experiment(
                exp,
                args.store,
                executor=args.executor,
                workers=workers,
                fresh=args.fresh,
                address=args.address,
                lease_s=args.lease_s,
                progress=not args.quiet,
                ray_init=ray_init,
                claim_until=claim_until,
            )
    except Terminated:
        print(
            f"perdpp bench: terminated (SIGTERM); finished cells stay in {args.store} and running ones were "
            f"handed back: rerun the same command to resume",
            file=sys.stderr,
        )
        return TERMINATED
    except (StoreError, ConnectionError) as exc:
        raise UserError(str(exc)) from None
    elsewhere = out.done_after - out.done_before - out.committed
    by_others = f", {elsewhere} by another bench" if elsewhere else ""
    print(
        f"perdpp bench: {out.experiment}: {out.done_after}/{out.total} cells done "
        f"({out.committed} run now, {out.done_before} already done{by_others}) in {args.store}; "
        f"wall {time.monotonic() - t0:.0f} s",
        file=sys.stderr,
    )
    left = out.total - out.done_after
    window_ended = claim_until is not None and left > 0 and not out.failures and time.time() >= claim_until
    if window_ended:
        print(
            f"perdpp bench: --claim-for {args.claim_for} ended the claims: {left} cell{'' if left == 1 else 's'} left; "
            "rerun the same command to resume",
            file=sys.stderr,
        )
    for f in out.failures:
        print(f"perdpp bench: failed: {f}", file=sys.stderr)
    return 0 if out.ok or window_ended else 1
