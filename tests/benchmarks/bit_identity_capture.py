"""Per-epoch curves of a fixed set of short trainings, timing aside, as one JSON file: run it before and after a
change that must not move results, on the same machine, and compare the two files byte for byte.

usage: .venv/bin/python tests/benchmarks/bit_identity_capture.py OUT.json

The set covers one-step, n-step, Elastic DQN and PDED; uniform, per and per_dpp replay; one seed and
lockstep groups of up to 10; Double DQN, active gradient clipping, both per_dpp refresh modes and its
quality kernel; a generated map with random starts. Four epochs of 500 steps each, learning from step 300.
Results are the same on every x86-64 CPU (``tests/golden`` checks that), so files made on different
machines compare too. Not collected by pytest.
"""

import json
import sys

from perdpp import agents

TIMING = {"wall_s", "clustering_s", "steps_per_s", "timing", "learner_s", "sampler_s", "env_s", "other_s"}

CONFIGS = [
    ("dqn", "uniform", "map1", [0], {}),
    ("dqn", "uniform", "map3", list(range(10)), {}),
    ("elastic", "uniform", "map1", [1], {}),
    ("elastic", "uniform", "map2", list(range(10)), {}),
    ("elastic", "per_dpp", "map1", [0], {}),
    ("elastic", "per_dpp", "map3", list(range(10)), {}),
    ("elastic", "per_dpp", "map2", [3, 4], {}),
    ("dqn", "per", "map2", [0, 1], {}),
    ("nstep", "per_dpp", "sparse16@3", [0, 1, 2], {"env.random_start": True, "agent.n_step": 3}),
    ("dqn", "uniform", "map1", [5], {"agent.max_grad_norm": 0.05}),
    ("elastic", "per_dpp", "map1", [0, 1, 2, 3], {"agent.double": True}),
    ("dqn", "per_dpp", "map3", [2], {"agent.double": True}),
    ("elastic", "per_dpp", "map2", [0, 1], {"sampler.refresh": "chosen"}),
    ("elastic", "per_dpp", "map1", [7], {"sampler.kernel": "quality"}),
    ("dqn", "uniform", "map2", [0, 1, 2], {"agent.double": True}),
]


def strip(x):
    """``x`` without its timing fields (they differ between any two runs)."""
    if isinstance(x, dict):
        return {k: strip(v) for k, v in x.items() if k not in TIMING}
    if isinstance(x, list):
        return [strip(v) for v in x]
    return x


def main(path: str) -> None:
    out = []
    for agent, sampler, map_name, seeds, extra in CONFIGS:
        cfg = agents.build(
            agent,
            sampler,
            overrides={
                "env.map": map_name,
                "train.epochs": 4,
                "train.epoch_steps": 500,
                "agent.learning_starts": 300,
                **extra,
            },
        )
        results = agents.train(cfg, seeds)
        out.append({"cfg": [agent, sampler, map_name, seeds, extra], "results": [strip(r.to_dict()) for r in results]})
        print(agent, sampler, map_name, f"{len(seeds)} seeds", file=sys.stderr)
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(out, fh, sort_keys=True, default=str)


if __name__ == "__main__":
    main(sys.argv[1])
