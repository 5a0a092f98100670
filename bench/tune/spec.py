"""Everything one ``perdpp tune`` run needs, as one picklable value handed to each worker."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from perdpp.bench.refs import canonical_ref
from perdpp.bench.tune.defaults import PRUNERS  # noqa: F401 - re-exported
from perdpp.bench.tune.space import Space
from perdpp.bench.tune.trainer import DEFAULT_TRAINER


@dataclass(frozen=True)
class TuneSpec:
    """One study's settings.

    ``trials`` is the study's total of finished (complete or pruned) trials, shared by all
    workers on all machines. ``epochs`` is per map and per trial. ``fixed`` holds the
    ``--set`` overrides as ``(key, value)`` pairs. ``trainer`` is ``"module:name"`` so that
    spawned workers can import it.
    """

    study: str
    storage: str
    agent: str
    maps: tuple[str, ...]
    seeds: tuple[int, ...]
    trials: int
    epochs: int
    space: Space
    fixed: tuple[tuple[str, object], ...] = ()
    pruner: str = "median"
    pruner_warmup: int | None = None  # epochs before pruning (median) / smallest budget (hyperband); None: default
    pruner_startup: int = 5  # median: finished trials before it prunes at all
    sampler_seed: int = 0
    workers: int = 1
    trainer: str = DEFAULT_TRAINER
    quiet: bool = False

    @property
    def fixed_dict(self) -> dict[str, object]:
        """``fixed`` as a dict."""
        return dict(self.fixed)

    def signature(self) -> dict[str, Any]:
        """What defines the objective; a resumed study must match it (trials/workers/pruner may change)."""
        return {
            "agent": self.agent,
            "maps": list(self.maps),
            "seeds": list(self.seeds),
            "epochs": self.epochs,
            "space": self.space.to_list(),
            "fixed": {k: v for k, v in self.fixed},
            "trainer": self.trainer,
        }


def signature_mismatch(stored: Mapping[str, Any], current: Mapping[str, Any]) -> str | None:
    """The first field in which a stored study signature differs from this run's, as a phrase."""
    flags = {
        "agent": "--agent",
        "maps": "--maps",
        "seeds": "--seeds",
        "epochs": "--epochs",
        "space": "the search space (--space/--extra)",
        "fixed": "--set",
        "trainer": "--trainer",
    }
    for key, flag in flags.items():
        if key == "trainer" and _same_ref(stored.get(key), current.get(key)):
            continue
        if stored.get(key) != current.get(key):
            if key == "space":
                return f"{flag}: the study searches {_keys(stored)}, this run {_keys(current)} or other ranges"
            return f"{flag} (study has {stored.get(key)!r}, this run {current.get(key)!r})"
    return None


def _same_ref(a: object, b: object) -> bool:
    """Two trainer references that name the same object (pre-namespace names included)."""
    return isinstance(a, str) and isinstance(b, str) and canonical_ref(a) == canonical_ref(b)


def _keys(sig: Mapping[str, Any]) -> str:
    return ",".join(str(p.get("key")) for p in sig.get("space") or [])
