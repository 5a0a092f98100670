"""A small results store made through the real store API, with no training.

Every field a leaderboard section reads is present, with values drawn from one
seeded generator, so a page built from it is the same on every run. The store
holds:

- ``paperlike``: DQN, Elastic DQN and PDED on map1 and map3, four seeds each,
  elastic transition-length histograms, held-out results, one seed that never
  found a path, and multi-agent cells (``env.kind = "multi"``) on ``multi_pair``;
- ``sweepy``: an Elastic DQN and PDED sweep over ``elastic.rule``;
- ``empty``: an experiment registered with no finished cell.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from perdpp import envs
from perdpp.agents import config as agent_config
from perdpp.bench.store import CellRecord, Provenance, Store, cell_key

PROVENANCE = Provenance(
    code_version="0.0.0",
    git_commit="0123456789abcdef",
    git_dirty=False,
    packages={"numpy": "2.0.0", "python": "3.12.0"},
    machine={"cpu": "Test CPU", "cpus": 2, "system": "Linux 6"},
)
OWNER = "test-host:1:synthetic"
EPOCHS = 6
SMALL = {"train.epochs": EPOCHS, "train.epoch_steps": 100, "train.final_window": 2}
ROWS = (("dqn", "uniform", "dqn+uniform"), ("elastic", "uniform", "elastic+uniform"), ("elastic", "per_dpp", "pded"))


def _curve(rng: np.random.Generator, final: float, elastic: bool) -> list[dict[str, Any]]:
    out = []
    for e in range(EPOCHS):
        ep: dict[str, Any] = {
            "epoch": e + 1,
            "success_rate": float(min(1.0, final * (e + 1) / EPOCHS + rng.uniform(0, 0.05))),
            "mean_return": float(rng.normal()),
            "episodes": 5,
            "epsilon": 1.0 - e / EPOCHS,
        }
        if elastic:
            ep["mean_steps"] = float(3.0 - 1.5 * e / EPOCHS + rng.uniform(0, 0.1))
        out.append(ep)
    return out


def single_result(
    rng: np.random.Generator,
    agent: str,
    sampler: str,
    map_name: str,
    seed: int,
    cfg: dict[str, Any],
    *,
    found: bool = True,
    heldout: bool = True,
) -> dict[str, Any]:
    """A :class:`agents.RunResult`-shaped dict (plus the runner's held-out fields)."""
    sol = envs.solve(envs.load_map(map_name))
    opt_len = len(sol.path) - 1
    final = float(np.clip(rng.normal(0.5 if agent == "dqn" else 0.6, 0.1), 0.0, 1.0))
    extra = int(rng.integers(0, 4))
    elastic = agent == "elastic"
    res: dict[str, Any] = {
        "agent": "pded" if sampler == "per_dpp" else agent,
        "sampler": sampler,
        "map": map_name,
        "map_digest": "digest-" + map_name,
        "seed": seed,
        "config": cfg,
        "config_hash": agent_config.config_hash(agent_config.from_flat(cfg)),
        "final_success": final,
        "convergence_epoch": int(rng.integers(1, EPOCHS + 1)),
        "greedy_success": bool(found and rng.random() < 0.7),
        "path_length": opt_len + extra if found else None,
        "turns": sol.turns + extra if found else None,
        "best_path_length": opt_len + extra if found else None,
        "best_turns": sol.turns + extra if found else None,
        "best_epoch": 3 if found else None,
        "optimal_length": opt_len,
        "optimal_turns": sol.turns,
        "optimal_path": [list(c) for c in sol.path],
        "env_steps": EPOCHS * 100,
        "updates": 400,
        "wall_s": float(rng.uniform(5, 9)),
        "steps_per_s": float(rng.uniform(800, 1200)),
        "final_path": [list(c) for c in sol.path],
        "best_path": [list(c) for c in sol.path] if found else None,
        "timing": {"env_s": 1.0},
        "d_hist": [int(x) for x in rng.integers(10, 200, size=6)] if elastic else [],
        "curve": _curve(rng, final, elastic),
        "group_seeds": [seed],
    }
    if heldout:
        recs = [{"map": m, "success": bool(rng.random() < 0.4)} for m in ("sparse16@1", "sparse16@2")]
        res["heldout"] = recs
        res["heldout_success"] = sum(r["success"] for r in recs) / len(recs)
    return res


def multi_result(rng: np.random.Generator, agent: str, sampler: str, seed: int, cfg: dict[str, Any]) -> dict[str, Any]:
    """A :class:`agents.multi.MultiRunResult`-shaped dict on a two-agent task."""
    joint = float(np.clip(rng.normal(0.4, 0.1), 0.0, 1.0))
    ok = bool(rng.random() < 0.6)
    lengths = [int(rng.integers(6, 10)), None if not ok else int(rng.integers(6, 10))]
    total = sum(x for x in lengths if x is not None) if ok else None
    return {
        "agent": "pded" if sampler == "per_dpp" else agent,
        "sampler": sampler,
        "map": "multi_pair",
        "map_digest": "digest-multi",
        "seed": seed,
        "k": 2,
        "placement_seed": None,
        "config": cfg,
        "config_hash": "x",
        "final_joint_success": joint,
        "convergence_epoch": int(rng.integers(1, EPOCHS + 1)),
        "final_agent_success": float(min(1.0, joint + 0.2)),
        "final_conflicts_per_episode": float(rng.uniform(0, 2)),
        "greedy_joint_success": ok,
        "greedy_agent_success": [True, ok],
        "greedy_conflicts": 1,
        "path_lengths": lengths,
        "sum_path_length": total,
        "optimal_lengths": [6, 6],
        "sum_optimal_length": 12,
        "best_sum_path_length": total,
        "best_epoch": 2 if ok else None,
        "env_steps": 600,
        "agent_steps": 1000,
        "updates": 300,
        "wall_s": float(rng.uniform(3, 5)),
        "steps_per_s": float(rng.uniform(300, 500)),
        "final_paths": [[[0, 0]], [[1, 1]]],
        "timing": {},
        "d_hist": [],
        "curve": [
            {"epoch": e + 1, "success_rate": joint * (e + 1) / EPOCHS, "joint_success_rate": joint}
            for e in range(EPOCHS)
        ],
        "final_success": joint,
        "greedy_success": ok,
        "path_length": total,
        "turns": None,
        "best_path_length": total,
        "best_turns": None,
        "optimal_length": 12,
        "optimal_turns": 2,
        "group_seeds": [seed],
    }


def _record(
    agent: str,
    sampler: str,
    label: str,
    map_name: str,
    seed: int,
    overrides: dict[str, Any],
    variant: str = "",
    revision: int | None = None,
) -> tuple[CellRecord, dict[str, Any]]:
    cfg = agent_config.build(agent, sampler, overrides={**SMALL, "env.map": map_name, **overrides})
    h = agent_config.config_hash(cfg)
    rec = CellRecord(
        cell_key(h, seed, revision),
        h,
        seed,
        agent,
        sampler,
        map_name,
        cfg.flat(),
        label,
        variant,
        **({} if revision is None else {"revision": revision}),
    )
    return rec, cfg.flat()


def paperlike(
    store: Store,
    rng: np.random.Generator,
    *,
    revision: int | None = None,
    skip: frozenset[tuple[str, str, int]] = frozenset(),
) -> None:
    """The ``paperlike`` experiment; ``skip`` names (label, map, seed) cells left unfinished."""
    cells, results = [], []
    for map_name in ("map1", "map3"):
        for agent, sampler, label in ROWS:
            for seed in range(4):
                rec, flat = _record(agent, sampler, label, map_name, seed, {}, revision=revision)
                cells.append(rec)
                found = not (label == "dqn+uniform" and map_name == "map3" and seed == 1)
                results.append(single_result(rng, agent, sampler, map_name, seed, flat, found=found))
    for agent, sampler, label in (ROWS[0], ROWS[2]):
        for seed in range(3):
            rec, flat = _record(agent, sampler, label, "multi_pair", seed, {"env.kind": "multi"}, revision=revision)
            cells.append(rec)
            results.append(multi_result(rng, agent, sampler, seed, flat))
    store.register_experiment(
        "paperlike",
        cells,
        source="test",
        description="A small paper-shaped grid. Synthetic.",
        protocol="six epochs of 100 steps",
        spec={"name": "paperlike"},
    )
    commit_cells(store, cells, results, skip)


def sweepy(store: Store, rng: np.random.Generator) -> None:
    """The ``sweepy`` experiment: ``elastic.rule`` swept for Elastic DQN and PDED on two maps."""
    cells, results = [], []
    for agent, sampler, label in ROWS[1:]:
        for map_name in ("map1", "map2"):
            for rule in ("table", "section"):
                for seed in range(3):
                    rec, flat = _record(
                        agent,
                        sampler,
                        label,
                        map_name,
                        seed,
                        {"elastic.rule": rule, "elastic.bank_size": 128},
                        variant=f"elastic.rule={rule}",
                    )
                    cells.append(rec)
                    res = single_result(rng, agent, sampler, map_name, seed, flat, heldout=False)
                    res["final_success"] = (0.7 if rule == "section" else 0.2) + seed / 100
                    results.append(res)
    store.register_experiment(
        "sweepy",
        cells,
        source="test",
        description="A sweep.",
        protocol="",
        spec={"name": "sweepy", "sweep": {"elastic.rule": ["table", "section"]}},
    )
    commit_cells(store, cells, results, frozenset())


def commit_cells(
    store: Store,
    cells: list[CellRecord],
    results: list[dict[str, Any]],
    skip: frozenset[tuple[str, str, int]] = frozenset(),
) -> None:
    """Claim and commit ``results`` for ``cells`` (one each, in order), leaving out the (label, map, seed) in
    ``skip``."""
    todo = [c for c in cells if (c.label, c.map, c.seed) not in skip]
    keys = [c.cell_key for c in todo]
    assert store.claim(OWNER, keys) == keys
    by_key = {c.cell_key: r for c, r in zip(cells, results)}
    for k in keys:
        assert store.commit_result(OWNER, k, by_key[k], PROVENANCE, group_seeds=[by_key[k]["seed"]])


def build(path: Path) -> Path:
    """Write the whole synthetic store at ``path``; returns it."""
    rng = np.random.default_rng(1234)
    with Store(path) as store:
        paperlike(store, rng)
        sweepy(store, rng)
        store.register_experiment("empty", [], source="test", description="Nothing run yet.")
    return path
