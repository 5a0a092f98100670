"""Golden cells: short trainings whose results are committed, to show a run gives the same numbers on every CPU.

Each cell is one agent x sampler x task at a small budget. Its fingerprint is the final
success (exact float), a sha256 of the per-epoch results with timing left out (the
curves), and a sha256 of the trained online weights' bytes. ``golden_cells.json`` holds
the fingerprints made on one machine; ``tests/golden/test_golden.py`` recomputes them in
the test process, inside a lockstep group of 4, and in child processes that imitate other
CPUs (a scalar ATen, a generic numba target with an empty cache, MKL's AVX2 branch, more
threads) and requires every one to be equal.

usage: .venv/bin/python tests/golden/cells.py check [CELL ...]   (prints JSON fingerprints, exit 1 on a mismatch)
       .venv/bin/python tests/golden/cells.py write                (rewrites golden_cells.json: only after a change
                                                                    that is meant to move results)
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import platform
import sys
from pathlib import Path
from typing import Any

from perdpp import agents

GOLDEN = Path(__file__).with_name("golden_cells.json")

#: Timing fields differ between any two runs; ``group_seeds`` names the group a seed trained in; ``config``
#: (every key's value) is left to ``config_hash``, which stays, so a key added at its default moves no fingerprint.
_NOT_RESULTS = {
    "config",
    "wall_s",
    "clustering_s",
    "steps_per_s",
    "timing",
    "learner_s",
    "sampler_s",
    "env_s",
    "other_s",
    "group_seeds",
}

_SHORT = {"train.epochs": 4, "train.epoch_steps": 500, "agent.learning_starts": 200, "agent.eps_decay_steps": 1000}

#: name -> (agent, sampler, seed, overrides).
CELLS: dict[str, tuple[str, str, int, dict[str, Any]]] = {
    "dqn-uniform": ("dqn", "uniform", 0, {"env.map": "map1"}),
    "dqn-per": ("dqn", "per", 1, {"env.map": "map2"}),
    "dqn-per_rank": ("dqn", "per_rank", 2, {"env.map": "map1", "sampler.alpha": 0.7, "sampler.beta0": 0.5}),
    "dqn-per_dpp-double": ("dqn", "per_dpp", 2, {"env.map": "map3", "agent.double": True}),
    "nstep-per": ("nstep", "per", 3, {"env.map": "sparse16@3", "env.random_start": True}),
    "nstep-laber": ("nstep", "laber", 1, {"env.map": "map2"}),
    "elastic-uniform": ("elastic", "uniform", 0, {"env.map": "map1"}),
    "elastic-per_laber": ("elastic", "per_laber", 0, {"env.map": "map3"}),
    "elastic-per_dpp": ("elastic", "per_dpp", 2, {"env.map": "map2"}),
    "pded": ("pded", "per_dpp", 1, {"env.map": "map1"}),
    "pded-multi": ("pded", "per_dpp", 0, {"env.kind": "multi", "env.map": "multi_pair"}),
    "dqn-cartpole-zoo": (
        "dqn",
        "uniform",
        1,
        {
            "env.kind": "gym",
            "env.map": "CartPole-v1",
            "agent.reward_scale": 1.0,
            "agent.train_freq": 16,
            "agent.gradient_steps": 8,
            "agent.target_unit": "env_steps",
            "agent.target_period": 10,
            "train.eval_episodes": 2,
        },
    ),
}
#: The MinAtar cell (the convolutional network, RMSProp, boolean replay): where the optional extra is installed.
_MINATAR = {
    "dqn-minatar": (
        "dqn",
        "per",
        0,
        {
            "env.kind": "gym",
            "env.map": "MinAtar/Breakout-v0",
            "agent.network": "minatar",
            "agent.hidden": "128",
            "agent.optimizer": "rmsprop",
            "agent.rmsprop_alpha": 0.95,
            "agent.rmsprop_eps": 0.01,
            "agent.rmsprop_centered": True,
            "agent.reward_scale": 1.0,
            "sampler.capacity": 2000,
        },
    ),
}


if importlib.util.find_spec("minatar") is not None:
    CELLS.update(_MINATAR)


def _timeless(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _timeless(v) for k, v in x.items() if k not in _NOT_RESULTS}
    if isinstance(x, list):
        return [_timeless(v) for v in x]
    return x


def config(name: str) -> agents.ExperimentConfig:
    """The configuration of cell ``name``."""
    agent, sampler, _, extra = CELLS[name]
    return agents.build(agent, sampler, overrides={**_SHORT, **extra})


def fingerprints(name: str, group: list[int] | None = None) -> dict[str, Any]:
    """The fingerprint of cell ``name``'s seed, trained alone or as one member of the lockstep ``group``."""
    seed = CELLS[name][2]
    seeds = [seed] if group is None else group
    trained = agents.train_group(config(name), seeds)
    i = seeds.index(seed)
    result = _timeless(trained.results[i].to_dict())
    weights = b"".join(p[i].contiguous().numpy().tobytes() for p in trained.networks.params)
    return {
        "final_success": result.get("final_success", result.get("final_joint_success")),
        "results_sha256": hashlib.sha256(json.dumps(result, sort_keys=True).encode()).hexdigest(),
        "weights_sha256": hashlib.sha256(weights).hexdigest(),
    }


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else the platform's machine type."""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.machine()


def committed() -> dict[str, dict[str, Any]]:
    """The committed fingerprints, by cell name."""
    return json.loads(GOLDEN.read_text(encoding="utf-8"))["cells"]


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("check", "write"):
        print(__doc__.split("usage:")[1], file=sys.stderr)
        return 2
    if argv[0] == "write":
        cells = {name: fingerprints(name) for name in CELLS}
        GOLDEN.write_text(
            json.dumps({"made_on": cpu_model(), "cells": cells}, indent=1, sort_keys=True) + "\n", encoding="utf-8"
        )
        return 0
    names = argv[1:] or list(CELLS)
    want = committed()
    got = {name: fingerprints(name) for name in names}
    print(json.dumps(got, sort_keys=True))
    return 0 if all(got[n] == want[n] for n in names) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
