"""Saving a trained group (networks, config, results) and evaluating it greedily later.

Layout of a run directory::

    config.json     {"agent": label, "config": flat config, "config_hash": ...}
    results.jsonl   one RunResult.to_dict() per seed
    networks.pt     {"seeds": [...], "hidden": [...], "params": [W1, b1, ...] stacked [S, ...]}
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
from perdpp.agents.loop import Networks
from perdpp.agents.result import RunResult
from perdpp.agents.seeds import STREAM_EVAL, stream_seed
from perdpp.agents.task_env import greedy_rollouts
from perdpp.envs.dynamics import ACTIONS, OBS_SIZE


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
    """Write ``config.json``, ``results.jsonl`` and ``networks.pt`` into ``directory`` (created)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    (d / "config.json").write_text(
        json.dumps({"agent": cfg.label, "config": cfg.flat(), "config_hash": config_hash(cfg)}, indent=2) + "\n"
    )
    with open(d / "results.jsonl", "w") as fh:
        for r in results:
            fh.write(json.dumps(r.to_dict()) + "\n")
    torch.save(
        {
            "seeds": list(networks.seeds),
            "hidden": list(networks.hidden),
            "params": [p.detach().clone() for p in networks.params],
        },
        d / "networks.pt",
    )
    return d


def load_run(directory: str | os.PathLike[str]) -> tuple[ExperimentConfig, list[RunResult], Networks]:
    """Read a directory written by ``save_run``; ``ValueError`` (one line naming the file) if it is not
    one, or if it is damaged or inconsistent (see ``_check_networks``)."""
    d = Path(directory)
    missing = [n for n in ("config.json", "results.jsonl", "networks.pt") if not (d / n).is_file()]
    if missing:
        raise ValueError(f"{d}: not a saved run (missing {', '.join(missing)})")
    cfg = _read_config(d / "config.json")
    results = _read_results(d / "results.jsonl")
    try:
        blob = torch.load(d / "networks.pt", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for a bad file; all mean the same here
        # torch's own text can run to a paragraph of advice about weights_only: its first sentence says it.
        first = (str(exc).strip().splitlines() or [""])[0].split(". ")[0][:100] or type(exc).__name__
        raise ValueError(f"{d}/networks.pt is not a saved checkpoint ({type(exc).__name__}: {first})") from None
    nets = _check_networks(d / "networks.pt", blob, cfg)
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


def _read_results(path: Path) -> list[RunResult]:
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
            out.append(RunResult.from_dict(row))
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
    if not isinstance(params, list) or len(params) != len(shapes):
        n = len(params) if isinstance(params, list) else type(params).__name__
        raise ValueError(f"{path}: params must be {len(shapes)} tensors for hidden {list(hidden)}, got {n}")
    for i, (p, shape) in enumerate(zip(params, shapes)):
        want = (len(seeds), *shape)
        if not isinstance(p, torch.Tensor):
            raise ValueError(f"{path}: params[{i}] is {type(p).__name__}, not a tensor")
        if p.dtype != torch.float32:
            raise ValueError(f"{path}: params[{i}] is {p.dtype}, expected torch.float32")
        if tuple(p.shape) != want:
            raise ValueError(
                f"{path}: params[{i}] has shape {tuple(p.shape)}, expected {want} "
                f"({len(seeds)} seeds, hidden {list(hidden)})"
            )
        if not bool(torch.isfinite(p).all()):
            raise ValueError(f"{path}: params[{i}] holds NaN or infinite weights (a diverged or damaged run)")
    return Networks(list(seeds), list(hidden), list(params))


def evaluate(
    directory: str | os.PathLike[str],
    map: str | None = None,
    episodes: int = 1,  # noqa: A002
    random_starts: bool = False,
    seed: int = 0,
) -> dict[str, Any]:
    """Greedy evaluation of every seed of a saved run.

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
