"""A cheap deterministic trainer with the ``bench.tune.trainer.Trainer`` protocol.

Success curves rise as ``q * (1 - exp(-(e + 1) / 4))`` plus per-seed noise, where the
quality ``q`` peaks at alpha = 0.6, beta0 = 0.4 and collapses for ``agent.lr > 0.01``
(the "deliberately bad" region the pruning test opens up). Each epoch sleeps
``PERDPP_TEST_SYNTH_SLEEP`` seconds (default 0.002) so that parallel workers overlap.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from perdpp.bench.tune.trainer import TrainOutcome

if TYPE_CHECKING:
    from perdpp.agents.loop import EpochHook

KEYS: dict[str, str] = {
    "sampler.candidate_multiple": "int",
    "sampler.alpha": "float",
    "sampler.beta0": "float",
    "sampler.bandwidth": "float",
    "agent.lr": "float",
    "agent.target_period": "int",
    "agent.eps_decay_steps": "int",
    "agent.eps_end": "float",
    "agent.gamma": "float",
    "elastic.rule": "str",
    "env.map": "str",
    "train.epochs": "int",
}
DEFAULTS: dict[str, object] = {
    "sampler.candidate_multiple": 4,
    "sampler.alpha": 0.6,
    "sampler.beta0": 0.4,
    "agent.lr": 1e-3,
    "train.epochs": 12,
    "env.map": "map1",
}


class Trainer:
    """See the module docstring."""

    def key_types(self) -> Mapping[str, str]:
        return dict(KEYS)

    def check(self, agent: str, overrides: Mapping[str, object]) -> None:
        if agent not in ("pded", "dqn"):
            raise ValueError(f"unknown agent {agent!r} (valid: dqn, pded)")
        for key, value in overrides.items():
            if key not in KEYS:
                raise ValueError(f"unknown config key {key!r}")
            if KEYS[key] == "float":
                float(value)  # type: ignore[arg-type]
        if float(overrides.get("sampler.alpha", 0.6)) < 0:  # type: ignore[arg-type]
            raise ValueError("config key sampler.alpha: bad value (expected float >= 0)")
        if int(overrides.get("train.epochs", 12)) < 1:  # type: ignore[arg-type]
            raise ValueError("config key train.epochs: bad value (expected int >= 1)")

    def unused_keys(self, agent: str, overrides: Mapping[str, object]) -> tuple[str, frozenset[str]]:
        if agent == "dqn":  # as the agents package: dqn replays uniformly
            return "the uniform sampler", frozenset(k for k in KEYS if k.startswith("sampler."))
        return "the per_dpp sampler", frozenset()

    def epochs(self, agent: str, overrides: Mapping[str, object]) -> int:
        return int(overrides.get("train.epochs", DEFAULTS["train.epochs"]))  # type: ignore[arg-type]

    def train(
        self, agent: str, overrides: Mapping[str, object], seeds: Sequence[int], on_epoch: EpochHook
    ) -> TrainOutcome:
        self.check(agent, overrides)
        cfg = {**DEFAULTS, **overrides}
        alpha, beta0 = float(cfg["sampler.alpha"]), float(cfg["sampler.beta0"])  # type: ignore[arg-type]
        c, lr = int(cfg["sampler.candidate_multiple"]), float(cfg["agent.lr"])  # type: ignore[arg-type]
        q = math.exp(-(((alpha - 0.6) / 0.35) ** 2) - ((beta0 - 0.4) / 0.6) ** 2) * (1 - 0.02 * abs(c - 6))
        if lr > 0.01:
            q *= 0.02
        epochs = self.epochs(agent, overrides)
        map_offset = sum(map(ord, str(cfg["env.map"])))
        rngs = [np.random.default_rng([s, map_offset]) for s in seeds]
        sleep = float(os.environ.get("PERDPP_TEST_SYNTH_SLEEP", "0.002"))
        curve = np.zeros((len(seeds), epochs))
        for e in range(epochs):
            base = q * (1 - math.exp(-(e + 1) / 4))
            curve[:, e] = np.clip([base + 0.03 * r.standard_normal() for r in rngs], 0.0, 1.0)
            on_epoch(e, curve[:, e].copy())
            if sleep:
                time.sleep(sleep)
        return TrainOutcome(success=curve, final_success=curve[:, -min(10, epochs) :].mean(axis=1))
