"""Saving a trained group (networks, config, results) and evaluating it greedily later.

Layout of a run directory (a maze run, ``env.kind = "single"``, or a Gymnasium task,
``env.kind = "gym"``; the multi-agent maze is not saved)::

    config.json     {"agent": label, "config": flat config, "config_hash": ...}
    results.jsonl   one result per seed (the task kind's type, ``to_dict()``)
    networks.pt     {"seeds": [...], "hidden": [...], "params": [W1, b1, ...] stacked [S, ...]}

A Gymnasium run's ``networks.pt`` has, besides those three keys, what rebuilds its
network: ``"kind": "gym"``, ``"env"`` (the id), ``"network"`` (``agent.network``: mlp or
minatar), ``"obs_shape"`` (list of ints), ``"obs_dim"``, ``"n_actions"`` and, for minatar,
``"conv_channels"``. ``params`` are the layers in ``agents.qnet``'s layout (``[S, rows,
cols]`` each: the MLP's ``qnet.param_shapes``, or ``agents.convnet.param_shapes``).
:func:`load_run` checks a checkpoint against the network that ``config.json`` and the
task's spaces rebuild, and refuses a damaged one in one line naming the file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium.vector import AutoresetMode

from perdpp import envs
from perdpp.agents import mlp, qnet
from perdpp.agents.config import ExperimentConfig, config_hash, from_flat
from perdpp.agents.convnet import ConvNet
from perdpp.agents.gym_task import GymTaskEnv, gym_task_of
from perdpp.agents.learner import build_network
from perdpp.agents.loop import Networks
from perdpp.agents.result import RunResult
from perdpp.agents.seeds import STREAM_EVAL, stream_seed
from perdpp.agents.task_env import greedy_rollouts
from perdpp.agents.tasks import task_kind
from perdpp.envs.dynamics import ACTIONS, OBS_SIZE
from perdpp.envs.gym_spec import GymTask

#: The task kinds (``env.kind``) whose runs are saved and evaluated.
SAVED_KINDS = ("single", "gym")
#: The keys of a Gymnasium run's ``networks.pt`` (a minatar network adds ``conv_channels``).
GYM_KEYS = ("seeds", "hidden", "params", "kind", "env", "network", "obs_shape", "obs_dim", "n_actions")


def check_save_target(directory: str | os.PathLike[str]) -> None:
    """``ValueError`` (one line) if ``save_run`` could not write a fresh run to ``directory``:
    called before training, so a bad ``--save`` costs nothing. An existing run is never
    overwritten; an empty folder is fine."""
    d = Path(directory)
    if d.exists():
        if not d.is_dir():
            raise ValueError(f"--save {d}: is a file (give a folder for the saved run)")
        if any(d.iterdir()):
            raise ValueError(f"--save {d}: already exists and is not empty (give a new folder, or remove it)")
        return
    for parent in d.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"--save {d}: {parent} is not a folder")
            if not os.access(parent, os.W_OK):
                raise ValueError(f"--save {d}: cannot create it in {parent} (not writable)")
            return


def save_run(
    directory: str | os.PathLike[str], cfg: ExperimentConfig, results: Sequence[RunResult], networks: Networks
) -> Path:
    """Write ``config.json``, ``results.jsonl`` and ``networks.pt`` into ``directory`` (created).

    ``ValueError`` (before anything is written) for a task kind that is not saved (valid:
    :data:`SAVED_KINDS`)."""
    blob = _checkpoint(cfg, networks)
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    (d / "config.json").write_text(
        json.dumps({"agent": cfg.label, "config": cfg.flat(), "config_hash": config_hash(cfg)}, indent=2) + "\n"
    )
    with open(d / "results.jsonl", "w") as fh:
        for r in results:
            fh.write(json.dumps(r.to_dict()) + "\n")
    torch.save(blob, d / "networks.pt")
    return d


def _checkpoint(cfg: ExperimentConfig, networks: Networks) -> dict[str, Any]:
    """What ``networks.pt`` holds for ``cfg`` (the module docstring)."""
    if cfg.env.kind not in SAVED_KINDS:
        raise ValueError(f"env.kind {cfg.env.kind}: runs of this kind are not saved (valid: {', '.join(SAVED_KINDS)})")
    blob: dict[str, Any] = {
        "seeds": list(networks.seeds),
        "hidden": list(networks.hidden),
        "params": [p.detach().clone() for p in networks.params],
    }
    if cfg.env.kind == "gym":
        task = gym_task_of(cfg)
        net, _ = _gym_network(cfg, task)
        blob.update(
            kind="gym",
            env=task.id,
            network=cfg.agent.network,
            obs_shape=list(task.obs_shape),
            obs_dim=task.obs_dim,
            n_actions=task.n_actions,
        )
        if isinstance(net, ConvNet):
            blob["conv_channels"] = net.conv_channels
    return blob


def _gym_network(cfg: ExperimentConfig, task: GymTask) -> tuple[Any, list[tuple[int, int]]]:
    """The network a Gymnasium run of ``cfg`` trains (``agents.learner``'s, ``agent.network`` on ``task``'s
    spaces) and its per-layer shapes."""
    net, shapes, _ = build_network(cfg.agent, [0], task.obs_dim, task.n_actions, task.obs_shape)
    return net, list(shapes)


def load_run(directory: str | os.PathLike[str]) -> tuple[ExperimentConfig, list[Any], Networks]:
    """Read a directory written by ``save_run``; ``ValueError`` (one line naming the file) if it is not
    one, or if it is damaged or inconsistent (see ``_check_networks`` and ``_check_gym_networks``).
    The results are the task kind's type (``agents.RunResult`` for the maze, ``GymRunResult``)."""
    d = Path(directory)
    missing = [n for n in ("config.json", "results.jsonl", "networks.pt") if not (d / n).is_file()]
    if missing:
        raise ValueError(f"{d}: not a saved run (missing {', '.join(missing)})")
    cfg = _read_config(d / "config.json")
    if cfg.env.kind not in SAVED_KINDS:
        raise ValueError(
            f"{d}/config.json: env.kind {cfg.env.kind!r} runs are not saved (valid: {', '.join(SAVED_KINDS)})"
        )
    task = _read_gym_task(d / "config.json", cfg) if cfg.env.kind == "gym" else None
    results = _read_results(d / "results.jsonl", task_kind(cfg).result_type)
    try:
        blob = torch.load(d / "networks.pt", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for a bad file; all mean the same here
        # torch's own text can run to a paragraph of advice about weights_only: its first sentence says it.
        first = (str(exc).strip().splitlines() or [""])[0].split(". ")[0][:100] or type(exc).__name__
        raise ValueError(f"{d}/networks.pt is not a saved checkpoint ({type(exc).__name__}: {first})") from None
    if task is None:
        nets = _check_networks(d / "networks.pt", blob, cfg)
    else:
        nets = _check_gym_networks(d / "networks.pt", blob, cfg, task)
    seeds = [r.seed for r in results]
    if nets.seeds != seeds:
        raise ValueError(
            f"{d}: networks.pt holds seeds {nets.seeds} but results.jsonl seeds {seeds}; "
            f"the files come from different runs"
        )
    return cfg, results, nets


def _read_config(path: Path) -> ExperimentConfig:
    try:
        meta = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: unreadable ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict):
        raise ValueError(
            f'{path}: config.json is not a saved run\'s config (expected an object with a "config" object)'
        )
    try:
        return from_flat(meta["config"])
    except (ValueError, TypeError, KeyError) as exc:
        raise ValueError(f"{path}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None


def _read_gym_task(path: Path, cfg: ExperimentConfig) -> GymTask:
    """The Gymnasium task of a saved run's config, with its network checked to build (one line naming
    ``config.json`` if the id cannot be made here, e.g. MinAtar without the minatar package)."""
    try:
        task = gym_task_of(cfg)
        _gym_network(cfg, task)
    except ValueError as exc:
        raise ValueError(f"{path}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    return task


def _read_results(path: Path, result_type: type = RunResult) -> list[Any]:
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: unreadable ({type(exc).__name__})") from None
    out = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            if not isinstance(row, dict) or not isinstance(row.get("seed"), int):
                raise TypeError("not a result object with an integer seed")
            out.append(result_type.from_dict(row))
        except (json.JSONDecodeError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: results.jsonl line {number} is not a run result ({str(exc)[:120]})") from None
    return out


def _check_networks(path: Path, blob: object, cfg: ExperimentConfig) -> Networks:
    """The checkpoint as ``Networks``, after checking it is what ``save_run`` writes for ``cfg``:
    the three keys, float32 tensors of the MLP's shapes (one row per seed), every weight finite."""
    if not isinstance(blob, dict):
        raise ValueError(f"{path} is not a saved run's networks (expected a dict, got {type(blob).__name__})")
    for key in ("seeds", "hidden", "params"):
        if key not in blob:
            raise ValueError(f"{path}: missing {key!r} (expected seeds, hidden, params)")
    seeds, hidden, params = blob["seeds"], blob["hidden"], blob["params"]
    if not isinstance(seeds, list) or not all(isinstance(s, int) for s in seeds) or not seeds:
        raise ValueError(f"{path}: seeds must be a non-empty list of integers, got {seeds!r}")
    if list(hidden) != list(cfg.agent.hidden):
        raise ValueError(f"{path}: hidden {list(hidden)} but config.json says agent.hidden {list(cfg.agent.hidden)}")
    shapes = qnet.param_shapes(OBS_SIZE, list(hidden), len(ACTIONS))
    _check_params(path, params, shapes, len(seeds), f"hidden {list(hidden)}")
    return Networks(list(seeds), list(hidden), list(params))


def _check_gym_networks(path: Path, blob: object, cfg: ExperimentConfig, task: GymTask) -> Networks:
    """The checkpoint of a Gymnasium run as ``Networks``, after checking it is what ``save_run`` writes for
    ``cfg``: the keys of :data:`GYM_KEYS`, the task, network and hidden sizes of ``config.json``, the
    observation shape and size and action count of ``task``'s spaces, and float32 tensors of the shapes
    of the network those rebuild (one row per seed), every weight finite."""
    if not isinstance(blob, dict):
        raise ValueError(f"{path} is not a saved run's networks (expected a dict, got {type(blob).__name__})")
    net, shapes = _gym_network(cfg, task)
    conv = isinstance(net, ConvNet)
    keys = GYM_KEYS + (("conv_channels",) if conv else ())
    for key in keys:
        if key not in blob:
            raise ValueError(f"{path}: missing {key!r} (a Gymnasium run's checkpoint has {', '.join(keys)})")
    seeds, hidden, params = blob["seeds"], blob["hidden"], blob["params"]
    if not isinstance(seeds, list) or not all(isinstance(s, int) for s in seeds) or not seeds:
        raise ValueError(f"{path}: seeds must be a non-empty list of integers, got {seeds!r}")
    if blob["kind"] != "gym":
        raise ValueError(f"{path}: kind {blob['kind']!r} but config.json says env.kind 'gym'")
    if blob["env"] != cfg.env.map:
        raise ValueError(f"{path}: env {blob['env']!r} but config.json says env.map {cfg.env.map!r}")
    if blob["network"] != cfg.agent.network:
        raise ValueError(
            f"{path}: network {blob['network']!r} but config.json says agent.network {cfg.agent.network!r}"
        )
    if not isinstance(hidden, list) or hidden != list(cfg.agent.hidden):
        raise ValueError(f"{path}: hidden {hidden!r} but config.json says agent.hidden {list(cfg.agent.hidden)}")
    expected: list[tuple[str, object]] = [
        ("obs_shape", list(task.obs_shape)),
        ("obs_dim", task.obs_dim),
        ("n_actions", task.n_actions),
    ]
    if conv:
        expected.append(("conv_channels", net.conv_channels))
    for key, want in expected:
        if not _same(blob[key], want):
            raise ValueError(
                f"{path}: {key} {blob[key]!r} but {task.id}'s {cfg.agent.network} network, as config.json and the "
                f"task's spaces rebuild it, has {want!r}"
            )
    _check_params(
        path, params, shapes, len(seeds), f"the {cfg.agent.network} network of {task.id} with hidden {hidden}"
    )
    return Networks(list(seeds), list(hidden), list(params))


def _same(got: object, want: object) -> bool:
    """``got == want`` with the same types throughout (an int is not a bool or a float; lists element-wise)."""
    if isinstance(want, list):
        return isinstance(got, list) and len(got) == len(want) and all(_same(g, w) for g, w in zip(got, want))
    return type(got) is type(want) and got == want


def _check_params(path: Path, params: object, shapes: Sequence[tuple[int, int]], n_seeds: int, net: str) -> None:
    """``ValueError`` (one line) unless ``params`` is one finite float32 tensor ``[n_seeds, *shape]`` per shape;
    ``net`` says which network the shapes are of (for the message)."""
    if not isinstance(params, list) or len(params) != len(shapes):
        n = len(params) if isinstance(params, list) else type(params).__name__
        raise ValueError(f"{path}: params must be {len(shapes)} tensors for {net}, got {n}")
    for i, (p, shape) in enumerate(zip(params, shapes)):
        want = (n_seeds, *shape)
        if not isinstance(p, torch.Tensor):
            raise ValueError(f"{path}: params[{i}] is {type(p).__name__}, not a tensor")
        if p.dtype != torch.float32:
            raise ValueError(f"{path}: params[{i}] is {p.dtype}, expected torch.float32")
        if tuple(p.shape) != want:
            raise ValueError(
                f"{path}: params[{i}] has shape {tuple(p.shape)}, expected {want} ({n_seeds} seeds, {net})"
            )
        if not bool(torch.isfinite(p).all()):
            raise ValueError(f"{path}: params[{i}] holds NaN or infinite weights (a diverged or damaged run)")


def evaluate(
    directory: str | os.PathLike[str],
    map: str | None = None,
    episodes: int = 1,  # noqa: A002
    random_starts: bool = False,
    seed: int = 0,
) -> dict[str, Any]:
    """Greedy evaluation of every seed of a saved run (a maze run; a Gymnasium run: :func:`evaluate_gym`).

    ``map``: evaluate on another map (default: the training map). With
    ``random_starts`` each episode starts from a free cell drawn from a generator
    derived from ``seed`` (the same cells for every trained seed); otherwise from the
    map's start, which is deterministic, so one episode suffices.
    Returns ``{"map", "episodes", "random_starts", "optimal_length", "optimal_turns",
    "seeds": [{"seed", "success_rate", "mean_length", "mean_turns", "path", ...}]}``;
    lengths are means over successful episodes (None if none succeeded), ``path`` the
    first episode's cells.
    """
    cfg, _, nets = load_run(directory)
    return evaluate_networks(cfg, nets, map, episodes, random_starts, seed)


def evaluate_networks(
    cfg: ExperimentConfig,
    nets: Networks,
    map: str | None = None,  # noqa: A002
    episodes: int = 1,
    random_starts: bool = False,
    seed: int = 0,
) -> dict[str, Any]:
    """:func:`evaluate` of trained networks in memory (``cfg`` is the configuration they trained with)."""
    if episodes < 1:
        raise ValueError("episodes must be >= 1")
    if cfg.env.kind == "gym":
        given = [name for name, on in (("map", map is not None), ("random_starts", random_starts)) if on]
        if given:
            raise ValueError(
                f"{', '.join(given)}: maze option{'s' if len(given) > 1 else ''}, not for a Gymnasium task "
                f"({cfg.env.map}); valid: episodes, seed"
            )
        return evaluate_gym(cfg, nets, episodes, seed)
    map_spec = map if map is not None else cfg.env.map
    maze = envs.load_map(map_spec)
    oracle = envs.solve(maze)
    num = len(nets.seeds)
    env = envs.MazeVectorEnv(
        num,
        map=maze,
        max_episode_steps=cfg.env.max_episode_steps,
        random_start=random_starts,
        autoreset_mode=AutoresetMode.DISABLED,
    )
    base = stream_seed(seed, STREAM_EVAL) % (2**31)
    per_seed: list[dict[str, Any]] = [
        {"seed": s, "successes": 0, "lengths": [], "turns": [], "path": None} for s in nets.seeds
    ]
    for ep in range(episodes):
        # Every trained seed sees the same start cell in episode ep.
        rollouts = greedy_rollouts(lambda x: mlp.forward_params(nets.params, x), env, reset_seed=[base + ep] * num)
        for rec, g in zip(per_seed, rollouts):
            if rec["path"] is None:
                rec["path"] = g["path"]
            if g["success"]:
                rec["successes"] += 1
                rec["lengths"].append(g["length"])
                rec["turns"].append(g["turns"])
    out = []
    for rec in per_seed:
        n_ok = rec["successes"]
        out.append(
            {
                "seed": rec["seed"],
                "success_rate": n_ok / episodes,
                "mean_length": float(np.mean(rec["lengths"])) if n_ok else None,
                "mean_turns": float(np.mean(rec["turns"])) if n_ok else None,
                "path": rec["path"],
            }
        )
    return {
        "map": str(map_spec),
        "map_digest": maze.digest(),
        "episodes": episodes,
        "random_starts": random_starts,
        "optimal_length": int(oracle.length),
        "optimal_turns": int(oracle.turns),
        "seeds": out,
    }


class _SavedPolicy:
    """What ``GymTaskEnv.greedy`` asks of a learner, ``q_values``, over saved parameters (flat ``[S, n]``)."""

    def __init__(self, net: Any, flat: np.ndarray) -> None:
        self.net, self.flat = net, flat

    def q_values(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q, acts = self.net.forward(self.flat, np.ascontiguousarray(obs, np.float32))
        return q, acts[-1]


def evaluate_gym(cfg: ExperimentConfig, nets: Networks, episodes: int = 1, seed: int = 0) -> dict[str, Any]:
    """Greedy episodes of every seed of a Gymnasium run, through the task env's own greedy rollout
    (``agents.gym_task.GymTaskEnv.greedy``: its time limit, or ``envs.gym_spec.UNLIMITED_EVAL_STEPS`` for
    an id without one).

    Episode ``ep`` of every trained seed resets its env with the same seed, derived from
    ``seed`` (``stream_seed(seed, STREAM_EVAL) % 2**31 + ep``, as the maze's random starts).
    Returns ``{"kind": "gym", "map" (the id), "map_digest", "episodes", "seed",
    "max_episode_steps" (None: no time limit), "step_limit" (where an episode is cut),
    "seeds": [{"seed", "mean_return", "std_return" (ddof 0), "mean_length", "returns",
    "lengths"}]}`` (returns and lengths per episode, in order).
    """
    if episodes < 1:
        raise ValueError("episodes must be >= 1")
    num = len(nets.seeds)
    task_env = GymTaskEnv(cfg, num)
    task = task_env.task
    net, _ = _gym_network(cfg, task)
    policy = _SavedPolicy(net, mlp.flatten(nets.params))
    base = stream_seed(seed, STREAM_EVAL) % (2**31)
    returns = np.zeros((num, episodes))
    lengths = np.zeros((num, episodes), np.int64)
    for ep in range(episodes):
        task_env.eval_seeds = [base + ep] * num  # the reset seed of greedy's episode, the same for every seed
        for i, g in enumerate(task_env.greedy(policy)):  # greedy asks of its learner q_values alone
            returns[i, ep], lengths[i, ep] = g["return"], g["length"]
    for env in (*task_env.envs, *task_env.eval_envs):
        env.close()
    return {
        "kind": "gym",
        "map": task.id,
        "map_digest": task.digest(),
        "episodes": episodes,
        "seed": seed,
        "max_episode_steps": task.max_episode_steps,
        "step_limit": task.eval_step_limit,
        "seeds": [
            {
                "seed": s,
                "mean_return": float(np.mean(returns[i])),
                "std_return": float(np.std(returns[i])),
                "mean_length": float(np.mean(lengths[i])),
                "returns": [float(r) for r in returns[i]],
                "lengths": [int(n) for n in lengths[i]],
            }
            for i, s in enumerate(nets.seeds)
        ],
    }
