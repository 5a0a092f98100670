"""Agents of the PER-DPP benchmark: DQN, n-step DQN, Elastic DQN and PER-DPP-Elastic DQN.

Quick use::

    from perdpp import agents
    cfg = agents.config.build("pded", overrides={"env.map": "map1", "train.epochs": 20})
    results = agents.train(cfg, seeds=[0, 1, 2])      # one lockstep group
    print(results[0].to_dict()["final_success"])

- ``agents.available()`` / ``agents.make(name, sampler, overrides)`` / ``agents.default_sampler(name)``:
  the registry (``dqn``, ``nstep``, ``elastic``, ``pded`` = elastic + per_dpp).
- ``agents.config``: every tunable as one dotted key (``KEYS``, ``build``, ``config_hash``).
- ``agents.train(cfg, seeds, progress)`` -> ``list[RunResult]``; ``agents.train_group`` also
  returns the networks; ``agents.save_run`` / ``agents.evaluate`` persist and evaluate them.
- ``agents.parse_seeds("0-9,12")``: seed lists as typed on the command line.

The configuration and the registry load without torch; the training names (``train``,
``train_group``, ``make``, ``evaluate``...) import the training code when first used.
"""

from __future__ import annotations

import importlib
from typing import Any

from perdpp.agents import config
from perdpp.agents.config import ExperimentConfig, build, config_hash
from perdpp.agents.registry import AgentSpec, available, default_sampler, register
from perdpp.agents.seeds import parse_seeds

#: Names served on first use from the module that defines them (these load torch).
_LAZY = {
    "Agent": "perdpp.agents.agent",
    "make": "perdpp.agents.agent",
    "evaluate": "perdpp.agents.persist",
    "load_run": "perdpp.agents.persist",
    "save_run": "perdpp.agents.persist",
    "RunResult": "perdpp.agents.result",
    "Networks": "perdpp.agents.loop",
    "TrainedGroup": "perdpp.agents.loop",
    "train": "perdpp.agents.loop",
    "train_group": "perdpp.agents.loop",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'perdpp.agents' has no attribute {name!r}")


__all__ = [
    "Agent",
    "AgentSpec",
    "ExperimentConfig",
    "Networks",
    "RunResult",
    "TrainedGroup",
    "available",
    "build",
    "config",
    "config_hash",
    "default_sampler",
    "evaluate",
    "load_run",
    "make",
    "parse_seeds",
    "register",
    "save_run",
    "train",
    "train_group",
]
