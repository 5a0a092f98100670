"""The seam between the tuner and whatever trains one configuration on one map.

The tuner needs four things from a trainer: which configuration keys exist (to
validate a search space), which of them a configuration ignores (so that the space
follows the sampler), whether a configuration is valid (to fail with one line before
any worker starts), and the per-epoch success rates of a lockstep group of seeds.
``AgentsTrainer`` provides them from the ``agents`` package; any object with the same
methods can be named with ``perdpp tune --trainer MODULE:NAME``
(the tests use a cheap synthetic one).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from perdpp.bench.refs import import_module
from perdpp.bench.tune.defaults import DEFAULT_TRAINER  # noqa: F401 - re-exported

if TYPE_CHECKING:  # the hook type lives with the training loop; the tuner imports torch only to train
    from perdpp.agents.loop import EpochHook


@dataclass(frozen=True)
class TrainOutcome:
    """Per-seed results of one configuration on one map.

    ``success``: shape ``(S, E)``, the paper's per-epoch success rate in [0, 1] (share of
    the episodes ending in the epoch that reached the goal). ``final_success``: shape
    ``(S,)``, the paper's final convergence success (mean of the last epochs).
    """

    success: np.ndarray
    final_success: np.ndarray


@runtime_checkable
class Trainer(Protocol):
    """What the tuner calls; see the module docstring."""

    def key_types(self) -> Mapping[str, str]:
        """Every configuration key and its type name (``"int"``, ``"float"``, ``"str"``, ``"bool"``...)."""
        ...

    def check(self, agent: str, overrides: Mapping[str, object]) -> None:
        """Raise ``ValueError`` (one line naming the key) if the configuration is invalid."""
        ...

    def epochs(self, agent: str, overrides: Mapping[str, object]) -> int:
        """How many epochs this configuration trains (``train.epochs`` after defaults)."""
        ...

    def unused_keys(self, agent: str, overrides: Mapping[str, object]) -> tuple[str, frozenset[str]]:
        """``(who, keys)``: configuration keys this configuration does not read, and what ignores
        them (``"the uniform sampler"``); searching such a key would train the same thing twice."""
        ...

    def train(
        self, agent: str, overrides: Mapping[str, object], seeds: Sequence[int], on_epoch: EpochHook
    ) -> TrainOutcome:
        """Train ``seeds`` of one configuration; call ``on_epoch`` after each epoch where possible.

        An exception raised by ``on_epoch`` (Optuna's ``TrialPruned``) must propagate.
        """
        ...


class AgentsTrainer:
    """A ``Trainer`` over ``agents.config.build`` and the task kind's trainer (``agents.tasks``)."""

    def key_types(self) -> Mapping[str, str]:
        from perdpp.agents.config import KEYS

        return {k.key: k.type for k in KEYS}

    def check(self, agent: str, overrides: Mapping[str, object]) -> None:
        from perdpp.agents.config import build
        from perdpp.agents.tasks import task_kind
        from perdpp.bench.limits import check_config

        cfg = build(agent, None, dict(overrides))
        check_config(cfg)
        kind = task_kind(cfg)
        if not kind.tunable:
            raise ValueError(
                f"config key env.kind: perdpp tune does not tune env.kind={kind.name} "
                "(it tunes the single-agent maze, env.kind=single)"
            )
        kind.load_map(cfg)  # the config only knows it is a string; training would fail late

    def epochs(self, agent: str, overrides: Mapping[str, object]) -> int:
        from perdpp.agents.config import build

        return int(build(agent, None, dict(overrides)).train.epochs)

    def unused_keys(self, agent: str, overrides: Mapping[str, object]) -> tuple[str, frozenset[str]]:
        from dataclasses import fields

        from perdpp.agents.config import SamplerConfig, build
        from perdpp.samplers.registry import param_defaults

        cfg = build(agent, None, dict(overrides))
        used = set(param_defaults(cfg.sampler.name)) | {"name", "capacity"}  # storage keys every sampler reads
        keys = frozenset(f"sampler.{f.name}" for f in fields(SamplerConfig) if f.name not in used)
        return f"the {cfg.sampler.name} sampler", keys

    def train(
        self, agent: str, overrides: Mapping[str, object], seeds: Sequence[int], on_epoch: EpochHook
    ) -> TrainOutcome:
        from perdpp.agents.config import build
        from perdpp.agents.loop import train_group
        from perdpp.agents.tasks import task_kind

        cfg = build(agent, None, dict(overrides))
        kind = task_kind(cfg)
        dicts = [r.to_dict() for r in train_group(cfg, list(seeds), on_epoch=on_epoch).results]
        success = np.array([[float(e["success_rate"]) for e in d["curve"]] for d in dicts], dtype=np.float64)
        final = np.array([float(d[kind.primary_metric]) for d in dicts], dtype=np.float64)
        return TrainOutcome(success=success, final_success=final)


def load_trainer(ref: str) -> Trainer:
    """Resolve ``"module:name"`` to a trainer (a class is instantiated with no arguments)."""
    module_name, sep, attr = ref.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"--trainer: {ref!r} is not MODULE:NAME")
    try:
        module = import_module(module_name)
    except ImportError as exc:
        # Only the import system's own path: adding the current folder would let a stray
        # file there shadow or stand in for what the user named.
        hint = ""
        if getattr(exc, "name", None) == module_name.split(".")[0]:
            hint = "; a module in the current folder needs PYTHONPATH=. (or an installed package)"
        raise ValueError(f"--trainer: cannot import {module_name!r} ({exc}){hint}") from None
    obj = getattr(module, attr, None)
    if obj is None:
        raise ValueError(f"--trainer: {module_name!r} has no attribute {attr!r}")
    trainer = obj() if isinstance(obj, type) else obj
    if not isinstance(trainer, Trainer):
        raise ValueError(f"--trainer: {ref!r} lacks key_types/check/epochs/unused_keys/train")
    return trainer
