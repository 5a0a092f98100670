"""``perdpp train``: train one configuration for a list of seeds (lockstep groups) and report per seed.

Example::

    perdpp train --agent pded --map map1 --seeds 0-9 --epochs 100 --set agent.lr=5e-4 --json
    perdpp train --agent dqn --env CartPole-v1 --seeds 0-9 --set train.epoch_steps=5000

``--env`` takes ``single`` (the paper's maze), ``multi`` (the multi-agent maze), ``gym``
with ``--map`` a Gymnasium id, or a Gymnasium id itself (``env.kind = gym``, ``env.map``
the id). ``--json`` prints one JSON object per seed (the task kind's result,
``agents.RunResult``, ``agents.multi.MultiRunResult`` or ``agents.gym_result.GymRunResult``,
as ``to_dict``), one per line.
Progress (a bar with ETA) goes to stderr unless ``--quiet``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from typing import TYPE_CHECKING

from perdpp.bench.errors import UserError
from perdpp.bench.grid import GridError, parse_set

if TYPE_CHECKING:  # the command imports torch (through agents) only when it runs
    from perdpp.agents.config import ExperimentConfig
    from perdpp.agents.gym_result import GymRunResult
    from perdpp.agents.multi.result import MultiRunResult
    from perdpp.agents.result import RunResult

# The built-in agents, for --help without importing torch (a test checks it against the registry).
AGENT_HELP = "dqn, nstep, elastic, pded or a plugin agent"


def parse_sets(items: Sequence[str]) -> dict[str, str]:
    """``["agent.lr=1e-3", ...]`` -> ``{"agent.lr": "1e-3"}`` (``bench.grid.parse_set``); a malformed item is a
    UserError."""
    try:
        return parse_set(items)
    except GridError as exc:
        raise UserError(str(exc)) from None


def build_config(
    agent: str,
    sampler: str | None,
    sets: Sequence[str],
    *,
    map_spec: str | None = None,
    epochs: int | None = None,
    extra: dict[str, object] | None = None,
) -> ExperimentConfig:
    """The config from CLI options (``--map``/``--epochs`` are shorthands for their keys).

    ``extra``: further keys from other options (``--env multi`` and its flags). The map is
    loaded as the configuration's task kind reads it, so a bad map is a one-line error now.
    """
    overrides: dict[str, object] = {**parse_sets(sets), **(extra or {})}
    if map_spec is not None:
        overrides["env.map"] = map_spec
    if epochs is not None:
        overrides["train.epochs"] = epochs
    from perdpp import agents
    from perdpp.agents.tasks import task_kind

    try:
        cfg = agents.build(agent, sampler, overrides)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    try:
        task_kind(cfg).load_map(cfg)
    except ValueError as exc:
        from perdpp.envs.gym_spec import is_gym_id

        flag = {"single": "--map", "multi": "--map/--num-agents", "gym": "--env"}[cfg.env.kind]
        hint = (
            f" (a Gymnasium id: give --env {cfg.env.map})" if cfg.env.kind != "gym" and is_gym_id(cfg.env.map) else ""
        )
        raise UserError(f"{flag}: {str(exc).splitlines()[0]}{hint}") from None
    return cfg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train one agent configuration for some seeds and report per seed",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--agent", required=True, help=f"agent: {AGENT_HELP}")
    p.add_argument("--sampler", help="replay sampler (default: the agent's own, e.g. pded -> per_dpp)")
    p.add_argument("--map", help="map1..map3, <family>@<seed> (e.g. sparse16@3) or a map file (key env.map)")
    p.add_argument("--seeds", default="0", help="seeds: 0-9, 0,3,5 or a mix (default: 0)")
    p.add_argument("--epochs", type=int, help="number of epochs (key train.epochs)")
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set a config key (repeatable); perdpp config --list shows them",
    )
    p.add_argument(
        "--group-size", type=int, default=0, help="seeds per lockstep group (default: all seeds in one group)"
    )
    p.add_argument(
        "--env",
        default="single",
        metavar="single|multi|gym|GYM_ID",
        help="single: the paper's maze; multi: the PettingZoo multi-agent maze, one parameter-shared "
        "Q-network per seed (map: a letters map such as multi_cross, or a single-agent map with "
        "--num-agents placed agents); a Gymnasium id such as CartPole-v1 (or gym with --map the id): "
        "any with a Discrete action space and a float or boolean Box observation, episodes ending at its "
        "registered time limit, scored by episode return",
    )
    p.add_argument(
        "--num-agents",
        type=int,
        metavar="K",
        help="multi: number of agents (default: every letter pair of a letters map, 3 on other maps)",
    )
    p.add_argument(
        "--placement-seed",
        type=int,
        default=0,
        metavar="N",
        help="multi: seed that places the agents' starts and goals on a single-agent map (default 0)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object per seed, one per line")
    p.add_argument(
        "--save",
        metavar="DIR",
        help="write the trained networks, config and results to DIR (maze and Gymnasium runs; perdpp eval DIR)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)


class _Bar:
    """The suite's progress line over env steps, summed over the lockstep groups, on stderr."""

    def __init__(self, total: int, enabled: bool) -> None:
        from perdpp.bench.progress import ProgressBar

        self.bar = ProgressBar(total, enabled=enabled, unit="env steps")
        self.offset = 0

    def __call__(self, done: int, total: int) -> None:
        self.bar.update(self.offset + done)

    def next_group(self, steps: int) -> None:
        self.offset += steps

    def close(self) -> None:
        self.bar.close()


def _run(args: argparse.Namespace) -> int:
    import torch

    from perdpp import agents
    from perdpp.bench.limits import check_config, parse_seeds

    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        raise UserError(f"--seeds: {exc}") from None
    if args.group_size < 0:
        raise UserError("--group-size must be >= 0")
    if args.epochs is not None and args.epochs < 1:
        raise UserError("--epochs must be >= 1")
    cfg = build_config(
        args.agent, args.sampler, args.sets, map_spec=args.map, epochs=args.epochs, extra=_env_keys(args)
    )
    if args.save and cfg.env.kind not in ("single", "gym"):
        raise UserError(f"--save is not available with --env {cfg.env.kind} (valid: --env single, or a Gymnasium id)")
    if args.save:
        from perdpp.agents.persist import check_save_target

        try:
            check_save_target(args.save)  # before training: a bad --save costs nothing
        except ValueError as exc:
            raise UserError(str(exc)) from None
    size = args.group_size or len(seeds)
    try:
        check_config(cfg, min(size, len(seeds)))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    groups = [seeds[i : i + size] for i in range(0, len(seeds), size)]
    steps = cfg.train.epochs * cfg.train.epoch_steps
    bar = _Bar(steps * len(groups), enabled=not args.quiet)
    results: list = []
    nets = []
    from perdpp.agents.learner import Diverged

    try:
        for g in groups:
            trained = agents.train_group(cfg, g, progress=bar)
            bar.next_group(steps)
            results += trained.results
            nets.append(trained.networks)
    except Diverged as exc:
        raise UserError(str(exc)) from None
    finally:
        bar.close()
    if args.save:
        merged = agents.Networks(
            [s for n in nets for s in n.seeds],
            list(cfg.agent.hidden),
            [torch.cat([n.params[i] for n in nets]) for i in range(len(nets[0].params))],
        )
        try:
            agents.save_run(args.save, cfg, results, merged)
        except OSError as exc:
            raise UserError(f"--save: cannot write {args.save}: {exc.strerror or exc}") from None
    if args.json:
        for r in results:
            print(json.dumps(r.to_dict()))
    elif cfg.env.kind == "multi":
        _print_multi_table(cfg, results)
    elif cfg.env.kind == "gym":
        _print_gym_table(cfg, results)
    else:
        _print_table(cfg, results)
    return 0


def _env_keys(args: argparse.Namespace) -> dict[str, object]:
    """The config keys that ``--env`` and its flags set."""
    if args.env not in ("single", "multi"):
        return _gym_keys(args)
    if args.env == "single":
        if args.num_agents is not None or args.placement_seed:
            raise UserError(
                f"{'--num-agents' if args.num_agents is not None else '--placement-seed'} needs --env multi"
            )
        return {}
    keys: dict[str, object] = {"env.kind": args.env}
    if args.map is None:
        keys["env.map"] = "multi_cross"
    if args.num_agents is not None:
        if args.num_agents < 1:
            raise UserError(f"--num-agents must be >= 1, got {args.num_agents}")
        keys["env.agents"] = args.num_agents
    if args.placement_seed:
        keys["env.placement_seed"] = args.placement_seed
    return keys


def _gym_keys(args: argparse.Namespace) -> dict[str, object]:
    """``--env gym --map ID`` or ``--env ID``: ``env.kind = gym`` with the id in ``env.map``."""
    if args.num_agents is not None or args.placement_seed:
        raise UserError(f"{'--num-agents' if args.num_agents is not None else '--placement-seed'} needs --env multi")
    if args.env == "gym":
        if args.map is None:
            raise UserError("--env gym needs --map with a Gymnasium id (e.g. --map CartPole-v1), or give --env ID")
        return {"env.kind": "gym"}
    if args.map is not None:
        raise UserError(f"--map: not with --env {args.env} (the Gymnasium id is the task)")
    return {"env.kind": "gym", "env.map": args.env}


def _print_gym_table(cfg: ExperimentConfig, results: Sequence[GymRunResult]) -> None:
    r0 = results[0]
    limit = "no time limit" if r0.max_episode_steps is None else f"time limit {r0.max_episode_steps} steps"
    print(
        f"{cfg.label} + {cfg.sampler.name} on {r0.map} ({limit}), "
        f"{cfg.train.epochs} epochs x {cfg.train.epoch_steps} steps, final window {cfg.train.final_window} epochs"
    )
    print(f"{'seed':>5} {'final return':>12} {'episodes':>8} {'greedy':>7} {'best greedy':>11} {'steps/s':>8}")
    for r in results:
        fin = "-" if r.final_return is None else f"{r.final_return:.1f}"
        print(
            f"{r.seed:>5} {fin:>12} {r.final_episodes:>8} {r.greedy_return:>7.1f} {r.best_greedy_return:>11.1f} "
            f"{r.steps_per_s:>8.0f}"
        )


def _print_multi_table(cfg: ExperimentConfig, results: Sequence[MultiRunResult]) -> None:
    r0 = results[0]
    print(
        f"{cfg.label} + {cfg.sampler.name} on {cfg.env.map}, {r0.k} agents (sum of individual optima: "
        f"{r0.sum_optimal_length} moves), {cfg.train.epochs} epochs x {cfg.train.epoch_steps} steps"
    )
    print(f"{'seed':>5} {'joint':>6} {'agent':>6} {'conflicts/ep':>12} {'greedy':>6} {'sum len':>7} {'best sum':>8}")
    for r in results:
        print(
            f"{r.seed:>5} {r.final_joint_success:>6.3f} {r.final_agent_success:>6.3f} "
            f"{r.final_conflicts_per_episode:>12.2f} {str(r.greedy_joint_success):>6} "
            f"{_fmt(r.sum_path_length):>7} {_fmt(r.best_sum_path_length):>8}"
        )


def _fmt(v: object) -> str:
    return "-" if v is None else str(v)


def _print_table(cfg: ExperimentConfig, results: Sequence[RunResult]) -> None:
    from perdpp import agents

    r0 = results[0]
    print(
        f"{cfg.label} + {cfg.sampler.name} on {cfg.env.map} (oracle: {r0.optimal_length} moves, "
        f"{r0.optimal_turns} turns), {cfg.train.epochs} epochs x {cfg.train.epoch_steps} steps, "
        f"config {agents.config_hash(cfg)[:12]}"
    )
    print(
        f"{'seed':>5} {'final':>6} {'conv':>5} {'greedy':>6} {'len':>4} {'turns':>5} {'best':>4} "
        f"{'bturn':>5} {'steps/s':>8}"
    )
    for r in results:
        print(
            f"{r.seed:>5} {r.final_success:>6.3f} {r.convergence_epoch:>5} {str(r.greedy_success):>6} "
            f"{_fmt(r.path_length):>4} {_fmt(r.turns):>5} {_fmt(r.best_path_length):>4} {_fmt(r.best_turns):>5} "
            f"{r.steps_per_s:>8.0f}"
        )
